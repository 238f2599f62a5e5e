"""A user's own frames (maskgd.data.frames), made here from real Jacquard samples the way a user
would label them: a LabelMe outline per object, a grasp CSV, the depth map beside the image."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from maskgd.data import DatasetError, read_dataset
from maskgd.data.download import DatasetSource, fetch_dataset
from maskgd.masks import mask_iou

from conftest import outer_contours, write_frame


@pytest.fixture(scope="module")
def jacquard(jacquard_root):
    return read_dataset(jacquard_root, "jacquard")


def test_frames_read_back_what_the_user_labelled(jacquard, tmp_path):
    for index in range(3):
        write_frame(jacquard, index, tmp_path / "bench", f"shot_{index}", corners=index == 2)
    frames = read_dataset(tmp_path, "frames")
    assert frames.sample_ids == ["bench_shot_0", "bench_shot_1", "bench_shot_2"] and not frames.notes
    for index, frame in enumerate(frames):
        original = jacquard[index]
        assert frame.object_id == original.object_id
        np.testing.assert_allclose(
            [g.as_tuple() for g in frame.grasps], [g.as_tuple() for g in original.grasps], atol=1e-3
        )
        np.testing.assert_array_equal(frame.rgb, original.rgb)
        np.testing.assert_array_equal(frame.depth, original.depth)
        # A LabelMe outline is filled: Jacquard's own masks have holes where the outline has none.
        outline = cv2.drawContours(np.zeros(original.mask.shape, np.uint8), outer_contours(original.mask), -1, 1, -1)
        assert mask_iou(frame.mask, outline > 0) > 0.99


def test_what_is_missing_is_said_and_bad_rows_are_named(jacquard, tmp_path):
    write_frame(jacquard, 0, tmp_path, "with_everything")
    write_frame(jacquard, 1, tmp_path, "no_depth", depth=False)
    shutil.copy(jacquard[2].path, tmp_path / "no_grasps.png")
    frames = read_dataset(tmp_path, "frames")
    assert frames.sample_ids == ["no_depth", "with_everything"]
    assert [s.path.name for s in frames.skipped] == ["no_grasps.png"] and "no grasp file" in frames.skipped[0].reason
    assert any("1 frames without <name>_depth.tiff" in note for note in frames.notes)
    listed = subprocess.run(
        [str(Path(sys.executable).parent / "maskgd"), "inspect", str(tmp_path), "--format", "frames", "--verify"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert json.loads(listed)["samples_with_depth"] == 1 and "needs depth" in listed

    (tmp_path / "no_grasps.png").unlink()
    (tmp_path / "with_everything_grasps.csv").write_text("x,y,theta,w,h\n10,20,30,40,nope\n")
    with pytest.raises(DatasetError, match=r"with_everything_grasps\.csv: line 2 is not five numbers"):
        read_dataset(tmp_path, "frames", strict=True)
    (tmp_path / "with_everything_grasps.csv").write_text("x,y,angle,w,h\n10,20,30,40,10\n")
    with pytest.raises(DatasetError, match="the header must name the columns x,y,theta,w,h"):
        read_dataset(tmp_path, "frames", strict=True)


def test_a_folder_of_frames_is_a_path_source(jacquard, tmp_path):
    for index in range(4):
        write_frame(jacquard, index, tmp_path / "mine", f"frame{index}")
    source = DatasetSource.from_params({"source": "path", "format": "frames", "path": str(tmp_path / "mine")})
    manifest = fetch_dataset(source, tmp_path / "raw" / "mine", tmp_path / "downloads")
    assert manifest["format"] == "frames" and manifest["samples"] == 4
    assert manifest["objects"] == len({jacquard[i].object_id for i in range(4)})
    assert read_dataset(tmp_path / "raw" / "mine", "frames").sample_ids == [f"frame{i}" for i in range(4)]
