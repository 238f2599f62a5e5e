"""The sets of real frames of the zero-shot check: the object grouping file (its reader, the committed
file for the official Cornell frames), and a set without true masks read and scored on real frames
with tiny untrained models."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from maskgd.augment import ViewConfig, grasp_in_frame
from maskgd.data import DatasetError, GraspDataset, SampleEntry
from maskgd.data.grouping import FrameObject, group_objects, read_grouping
from maskgd.evaluation import Methods, load_real_frames, real_frame_sets, render_report, score_real_frames
from maskgd.masks import target_mask, whiten
from maskgd.models.segmenter import Segmenter, SegmenterConfig
from maskgd.pipeline import Pipeline
from maskgd.segment import predict_masks
from test_predict import TINY_SEGMENTER, tiny_detector

from conftest import REPO

COMMITTED = REPO / "data" / "real_frames" / "cornell_01_objects.csv"
HEADER = "# how it was made\nimage_id,object,role\n"


def grouping_file(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "objects.csv"
    path.write_text(HEADER + body)
    return path


def test_a_grouping_file_gives_each_frame_its_object_and_role(tmp_path):
    path = grouping_file(tmp_path, "0100,remote,test\n\n# a comment between\n0101, remote ,test\n0102,mug,validation\n")
    assert read_grouping(path) == {
        "0100": FrameObject("remote", "test"),
        "0101": FrameObject("remote", "test"),
        "0102": FrameObject("mug", "validation"),
    }


@pytest.mark.parametrize(
    ("body", "line", "says"),
    [
        ("0100,remote,test\n0101,remote\n", 4, "is not 'image_id,object,role'"),
        ("0100,remote,train\n", 3, "role 'train'"),
        ("0100,remote,test\n0100,mug,test\n", 4, "listed a second time"),
        ("0100,remote,test\n0101,remote,validation\n", 4, "object 'remote' is validation here, test before"),
    ],
)
def test_a_bad_line_names_the_file_and_the_line(tmp_path, body, line, says):
    path = grouping_file(tmp_path, body)
    with pytest.raises(DatasetError, match=f"{path}: line {line}") as error:
        read_grouping(path)
    assert says in str(error.value)


def test_a_grouping_file_needs_its_header(tmp_path):
    path = tmp_path / "objects.csv"
    path.write_text("# no header\n0100,remote,test\n")
    with pytest.raises(DatasetError, match="line 2: the header must be"):
        read_grouping(path)


def indexed(*ids: str) -> GraspDataset:
    entries = [SampleEntry(sample_id=i, object_id=i, rgb_path=Path(f"pcd{i}r.png"), grasps=[]) for i in ids]
    return GraspDataset(format="cornell", root=Path("frames"), entries=entries, load=lambda entry: None)


def test_the_grouping_sets_object_ids_and_keeps_the_role_asked_for(tmp_path):
    path = grouping_file(tmp_path, "0100,remote,test\n0101,remote,test\n0102,mug,validation\n")
    grouped = group_objects(indexed("0100", "0101", "0102"), path, "test")
    assert [(e.sample_id, e.object_id) for e in grouped.entries] == [("0100", "remote"), ("0101", "remote")]
    assert [e.object_id for e in group_objects(indexed("0100", "0102"), path).entries] == ["remote", "mug"]
    with pytest.raises(ValueError, match="role must be one of"):
        group_objects(indexed("0100"), path, "train")


def test_a_frame_the_grouping_does_not_list_is_an_error_naming_it(tmp_path):
    path = grouping_file(tmp_path, "0100,remote,test\n")
    with pytest.raises(DatasetError, match=r"does not list frame 0101 \(pcd0101r.png\)"):
        group_objects(indexed("0100", "0101"), path, "test")


def test_the_committed_grouping_covers_the_official_frames_object_by_object():
    grouping = read_grouping(COMMITTED)
    assert list(grouping) == [f"{i:04d}" for i in range(100, 161)]
    # Consecutive frames of one object: each object's frames are one run.
    runs = [grouping[i].object for i in grouping]
    objects = list(dict.fromkeys(runs))
    assert len(objects) == 16 and sum(a != b for a, b in zip(runs, runs[1:], strict=False)) == len(objects) - 1
    # The rule of its header: every third object in frame order is a validation object.
    roles = {grouping[i].object: grouping[i].role for i in grouping}
    assert [roles[o] for o in objects] == ["validation" if n % 3 == 0 else "test" for n in range(1, 17)]


# Official frames of two test objects and one validation object, and two that cannot be used: 0102's
# rectangles are cut short, 0103 has no depth image.
FRAMES = {"0100": "remote", "0104": "stapler", "0105": "stapler", "0102": "stapler", "0103": "stapler"}
VALIDATION = {"0106": "glasses_green"}


@pytest.fixture
def cornell_set(cornell_official, tmp_path) -> dict:
    """A few official Cornell frames (links, not copies) and their grouping, as an evaluate.real_frames entry."""
    folder = tmp_path / "cornell" / "01"
    folder.mkdir(parents=True)
    for image_id in [*FRAMES, *VALIDATION]:
        for suffix in ("r.png", "d.tiff", "cpos.txt", "cneg.txt"):
            source = cornell_official / "01" / f"pcd{image_id}{suffix}"
            if (image_id, suffix) == ("0102", "cpos.txt"):
                (folder / source.name).write_text("".join(source.read_text().splitlines(keepends=True)[:3]))
            elif (image_id, suffix) != ("0103", "d.tiff"):
                (folder / source.name).symlink_to(source)
    lines = [f"{i},{o},test\n" for i, o in FRAMES.items()] + [f"{i},{o},validation\n" for i, o in VALIDATION.items()]
    objects = grouping_file(tmp_path, "".join(lines))
    return {"name": "cornell", "path": str(folder.parent), "format": "cornell", "crop": 320, "objects": str(objects)}


VIEW = ViewConfig(crop=320, size=64)


@pytest.fixture(scope="module")
def segmenter() -> Segmenter:
    torch.manual_seed(0)
    return Segmenter(SegmenterConfig(**TINY_SEGMENTER, inputs="rgbh")).eval()


def test_a_set_without_true_masks_loads_with_its_objects_and_its_skips(cornell_set, segmenter):
    (frames,) = real_frame_sets([cornell_set | {"role": "test"}])
    part = load_real_frames(frames, VIEW, segmenter)
    assert "true_masks" not in part and "true_whitened" not in part
    assert part["sample_ids"] == ["0100", "0104", "0105"]
    assert part["object_ids"] == ["remote", "stapler", "stapler"]
    assert len(part["predicted_masks"]) == len(part["whitened"]) == len(part["truths"]) == 3
    assert all(mask.shape == (64, 64) for mask in part["predicted_masks"])
    reasons = {skipped.path.name: skipped.reason for skipped in part["skipped"]}
    assert set(reasons) == {"pcd0102r.png", "pcd0103r.png"}
    assert "not a multiple of 4" in reasons["pcd0102r.png"] and "no depth image" in reasons["pcd0103r.png"]
    (every,) = real_frame_sets([cornell_set])  # no role: the validation object's frame too
    assert load_real_frames(every, VIEW, segmenter)["object_ids"][-1] == "glasses_green"


def test_a_set_without_true_masks_is_scored_without_true_mask_rows(cornell_set, segmenter):
    pipeline = Pipeline(segmenter, tiny_detector(), VIEW, angle_bins=19)
    methods = Methods(19, pipeline.detect, tiny_detector(), {"opening": 25, "jaw": 12})
    (frames,) = real_frame_sets([cornell_set | {"role": "test"}])
    block = score_real_frames(methods, frames, pipeline, seed=0)
    assert {"maskgd", "whole_image", "heuristic"} <= set(block)
    assert not {"maskgd_gt_mask", "heuristic_gt_mask"} & set(block)
    colour_camera = {"maskgd-maskgd_without_depth", "maskgd_without_depth-whole_image"}
    assert set(block["differences"]) == {"maskgd-whole_image", "maskgd-heuristic"} | colour_camera
    assert block["segmentation_iou"] is None and block["true_masks"].startswith("absent")
    # The masks' share of the view is the segmenter's masks' on these very frames (a table-wide blob shows here).
    masks = load_real_frames(frames, VIEW, segmenter)["predicted_masks"]
    assert block["mask_area_fraction"] == round(float(np.mean([m.mean() for m in masks])), 4)
    assert (block["images"], block["objects"], block["interval_over"], block["role"]) == (3, 2, "objects", "test")
    assert [Path(s["path"]).name for s in block["frames_skipped"]] == ["pcd0102r.png", "pcd0103r.png"]


def test_a_height_reading_segmenter_adds_mask_gd_as_a_colour_camera_runs_it(cornell_set, segmenter):
    pipeline = Pipeline(segmenter, tiny_detector(), VIEW, angle_bins=19)
    methods = Methods(19, pipeline.detect, tiny_detector(), {"opening": 25, "jaw": 12})
    (frames,) = real_frame_sets([cornell_set | {"role": "test"}])
    part = load_real_frames(frames, VIEW, segmenter)
    # The frames as the deployed pipeline whitens them for a colour camera: the objects found by colour.
    for image, whitened in zip(part["images"], part["whitened_without_depth"], strict=True):
        (mask,) = predict_masks(segmenter, [image], colour_only=True)
        np.testing.assert_array_equal(whitened, whiten(image, target_mask(mask)))
    block = score_real_frames(methods, frames, pipeline, seed=0)
    assert {"maskgd", "maskgd_without_depth", "whole_image", "heuristic"} <= set(block)
    assert {"maskgd-maskgd_without_depth", "maskgd_without_depth-whole_image"} <= set(block["differences"])


def test_a_target_larger_than_the_training_objects_is_whitened_in_a_wider_view_and_answers_in_its_own(
    cornell_set, segmenter
):
    (frames,) = real_frame_sets([cornell_set | {"role": "test"}])
    plain = load_real_frames(frames, VIEW, segmenter)
    assert plain["whitened_squares"] == [None] * 3  # no size learned: every view stays
    part = load_real_frames(frames, replace(VIEW, largest_object=1.0), segmenter)
    methods = Methods(19, Pipeline(segmenter, tiny_detector(), VIEW, angle_bins=19).detect)
    # The baselines keep the frames' views; Mask-GD's answers come from the wider views, in the first view's pixels.
    for key in ("images", "target_masks", "truths"):
        assert all(np.array_equal(a, b) for a, b in zip(plain[key], part[key], strict=True))
    # This untrained segmenter finds no object with depth (nothing to frame); GrabCut's by colour does.
    assert not any(m.any() for m in part["target_masks"]) and part["whitened_squares"] == [None] * 3
    framed = [square for square in part["whitened_without_depth_squares"] if square is not None]
    assert framed and all(side > VIEW.size for _, _, side in framed)
    for inputs in ("whitened", "whitened_without_depth"):
        bare = methods.predict("maskgd", {"whitened": part[inputs]})
        answers = methods.predict("maskgd", {"whitened": part[inputs], "whitened_squares": part[f"{inputs}_squares"]})
        for i, (grasp, square) in enumerate(zip(bare, part[f"{inputs}_squares"], strict=True)):
            assert answers[i] == (
                grasp if square is None or grasp is None else grasp_in_frame(grasp, square, VIEW.size)
            )


def test_a_set_that_cannot_be_read_is_skipped_whole_with_the_reason(cornell_set, segmenter, tmp_path):
    pipeline = Pipeline(segmenter, tiny_detector(), VIEW, angle_bins=19)
    methods = Methods(19, pipeline.detect, tiny_detector(), {"opening": 25, "jaw": 12})
    unlisted = grouping_file(tmp_path, "0100,remote,test\n")
    (frames,) = real_frame_sets([cornell_set | {"objects": str(unlisted), "role": "test"}])
    reason = score_real_frames(methods, frames, pipeline, seed=0)["skipped"]
    assert "does not list frames 0103 (" in reason and "pcd0106r.png" in reason
    (absent,) = real_frame_sets([cornell_set | {"path": str(tmp_path / "absent")}])
    assert "not a folder" in score_real_frames(methods, absent, pipeline, seed=0)["skipped"]


def test_the_sets_of_params_yaml_are_named_once_and_read_from_the_project(tmp_path):
    entry = {"name": "cornell", "path": "frames", "format": "cornell", "crop": 320, "objects": "objects.csv"}
    (frames,) = real_frame_sets([entry | {"role": "test"}], tmp_path)
    assert (frames.path, frames.objects, frames.role) == (tmp_path / "frames", tmp_path / "objects.csv", "test")
    assert real_frame_sets(None) == real_frame_sets([]) == []
    with pytest.raises(ValueError, match="names must differ"):
        real_frame_sets([entry, entry])
    with pytest.raises(ValueError, match="cornell: a role needs the grouping file"):
        real_frame_sets([entry | {"objects": None, "role": "test"}])


def test_the_report_gives_each_set_its_rows_and_what_its_masks_show():
    common = {"interval_over": "objects", "crop": 320, "path": "frames", "mask_area_fraction": 0.0812}
    jacquard = common | {"maskgd": 0.6, "maskgd_gt_mask": 0.7, "images": 28, "objects": 6, "segmentation_iou": 0.786}
    cornell = common | {
        "maskgd": 0.5,
        "whole_image": 0.25,
        "heuristic": 0.75,
        "images": 41,
        "objects": 11,
        "segmentation_iou": None,
        "true_masks": "absent: no true-mask rows, no segmentation IoU",
        "object_grouping": "objects.csv",
        "role": "test",
        "frames_skipped": [{"path": "pcd0102r.png", "reason": "cut short"}],
    }
    skipped = {"skipped": "elsewhere: not a folder"}
    report = render_report({"real_frames": {"jacquard": jacquard, "cornell": cornell, "mine": skipped}}, "s", "rgb")
    jacquard_part, cornell_part = report.split("## Real frames, zero-shot: `cornell`")
    assert "Segmentation IoU 0.786." in jacquard_part
    assert "| ours: Mask-GD with true masks (upper bound) | 70.0 |" in jacquard_part
    assert "41 real frames of 11 objects (`frames`, the test objects' frames of `objects.csv`)" in cornell_part
    assert "No true masks" in cornell_part and "8.1% of the view" in cornell_part
    assert "Frames that could not be used: 1 (`frames_skipped`)." in cornell_part
    rows = cornell_part.split("| method | top-1 accuracy |")[1].split("Real frames `mine`")[0]
    assert "true masks" not in rows and "| baseline: principal-axis heuristic (predicted masks) | 75.0 |" in rows
    assert "Real frames `mine`: skipped (elsewhere: not a folder)." in report
