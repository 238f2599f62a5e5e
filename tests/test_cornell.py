import json
import shutil

import numpy as np
import pytest

from maskgd.data import DatasetError, read_cornell
from maskgd.data.cornell import read_point_cloud_depth, read_rectangles, write_point_cloud, write_rectangles
from maskgd.data.images import write_depth
from maskgd.data.synthetic import SyntheticConfig, generate
from maskgd.grasp import Grasp

from conftest import SMALL_SYNTHETIC


@pytest.fixture
def cornell_copy(synthetic_root, tmp_path):
    root = tmp_path / "cornell"
    shutil.copytree(synthetic_root, root)
    return root


def test_reads_the_synthetic_output(synthetic_root):
    dataset = read_cornell(synthetic_root)
    written = json.loads((synthetic_root / "synthetic.json").read_text())
    summary = dataset.summary()
    assert summary["samples"] == written["images"] == SMALL_SYNTHETIC.images
    assert summary["objects"] == written["objects"] == SMALL_SYNTHETIC.objects
    assert summary["positive_rectangles"] == written["positive_rectangles"]
    assert summary["negative_rectangles"] == written["negative_rectangles"]
    assert dataset.skipped == [] and dataset.notes == []
    sample = dataset[0]
    assert sample.sample_id == "0100" and sample.path.name == "pcd0100r.png"
    assert sample.rgb.shape == (480, 640, 3) and sample.rgb.dtype == np.uint8
    assert sample.depth.shape == (480, 640) and sample.depth.dtype == np.float32
    assert sample.mask.dtype == bool and sample.mask.any()
    assert sample.background.shape == (480, 640, 3)
    assert all(isinstance(g, Grasp) for g in sample.grasps + sample.negatives)
    # z.txt groups the images of one object.
    objects = [entry.object_id for entry in dataset.entries]
    assert len(set(objects)) == SMALL_SYNTHETIC.objects
    assert all(objects.count(o) == SMALL_SYNTHETIC.images_per_object for o in set(objects))


def test_flat_layout_reads_like_folders(cornell_copy, tmp_path):
    flat = tmp_path / "flat"
    flat.mkdir()
    for path in cornell_copy.rglob("*"):
        if path.is_file():
            shutil.copy2(path, flat / path.name)
    assert read_cornell(flat).summary() == read_cornell(cornell_copy).summary()


def test_rectangle_file_round_trip(tmp_path):
    grasps = [Grasp(100.5, 200.25, 33.0, 40.0, 12.0), Grasp(10, 20, -80, 15, 30)]
    write_rectangles(tmp_path / "pcd0100cpos.txt", grasps)
    back, dropped = read_rectangles(tmp_path / "pcd0100cpos.txt")
    assert dropped == 0
    for a, b in zip(back, grasps, strict=True):
        np.testing.assert_allclose(a.as_tuple(), b.as_tuple(), atol=1e-3)


def test_nan_rectangles_are_dropped_and_counted(cornell_copy):
    path = cornell_copy / "01" / "pcd0101cpos.txt"
    kept = len(read_rectangles(path)[0])
    path.write_text(path.read_text() + "NaN NaN\n10 10\n20 10\n20 20\n")
    grasps, dropped = read_rectangles(path)
    assert (len(grasps), dropped) == (kept, 1)
    dataset = read_cornell(cornell_copy)
    assert dataset.dropped_rectangles == 1 and len(dataset) == SMALL_SYNTHETIC.images


def test_bad_label_files_are_skipped_with_reasons(cornell_copy):
    (cornell_copy / "01" / "pcd0100cpos.txt").write_text("")
    odd = cornell_copy / "01" / "pcd0101cpos.txt"
    odd.write_text("\n".join(odd.read_text().splitlines()[:-1]) + "\n")
    (cornell_copy / "01" / "pcd0102cpos.txt").write_text("1 2\n3 4\nfive 6\n7 8\n")
    (cornell_copy / "01" / "pcd0103cpos.txt").unlink()
    dataset = read_cornell(cornell_copy)
    assert len(dataset) == SMALL_SYNTHETIC.images - 4
    reasons = {s.path.name: s.reason for s in dataset.skipped}
    assert "pcd0100cpos.txt: no usable positive rectangle" in reasons["pcd0100r.png"]
    assert "pcd0101cpos.txt" in reasons["pcd0101r.png"] and "not a multiple of 4" in reasons["pcd0101r.png"]
    assert "line 3" in reasons["pcd0102r.png"]
    assert "pcd0103cpos.txt" in reasons["pcd0103r.png"]
    with pytest.raises(DatasetError, match="pcd0100cpos.txt"):
        read_cornell(cornell_copy, strict=True)


@pytest.mark.parametrize("workers", [1, 2])
def test_corrupt_image_names_the_file(cornell_copy, workers):
    image = cornell_copy / "01" / "pcd0104r.png"
    image.write_bytes(image.read_bytes()[:5000])
    dataset = read_cornell(cornell_copy)
    index = dataset.sample_ids.index("0104")
    with pytest.raises(DatasetError, match="pcd0104r.png.*corrupt or truncated"):
        dataset[index]
    rejected = dataset.verify(workers)
    assert [s.path for s in rejected] == [image]
    assert "0104" not in dataset.sample_ids and len(dataset) == SMALL_SYNTHETIC.images - 1


def test_depth_of_another_size_names_the_file(cornell_copy):
    write_depth(cornell_copy / "01" / "pcd0105d.tiff", np.ones((10, 10), np.float32))
    dataset = read_cornell(cornell_copy)
    with pytest.raises(DatasetError, match="pcd0105d.tiff: size 10x10 does not match"):
        dataset[dataset.sample_ids.index("0105")]


def test_depth_falls_back_to_the_point_cloud(tmp_path):
    config = SyntheticConfig(images=2, images_per_object=1, seed=3, tables_per_family=1)
    generate(tmp_path / "tiff", config)
    generate(tmp_path / "pcd", SyntheticConfig(**{**config.__dict__, "depth_format": "pcd"}))
    from_tiff, from_cloud = read_cornell(tmp_path / "tiff"), read_cornell(tmp_path / "pcd")
    assert from_cloud.entries[0].depth_path.name == "pcd0100.txt"
    np.testing.assert_allclose(from_cloud[0].depth, from_tiff[0].depth, atol=1e-6)


def test_point_cloud_holes_are_inpainted(tmp_path):
    depth = np.full((48, 64), 0.8, np.float32)
    depth[20:25, 30:35] = 0  # no return from the sensor there
    write_point_cloud(tmp_path / "pcd0100.txt", depth)
    read = read_point_cloud_depth(tmp_path / "pcd0100.txt", shape=(48, 64))
    np.testing.assert_allclose(read, 0.8, atol=1e-5)


def test_bad_point_cloud_names_the_file(tmp_path):
    (tmp_path / "pcd0100.txt").write_text("FIELDS x y z rgb index\nDATA ascii\n1 2 3 0 99999999\n")
    with pytest.raises(DatasetError, match="pcd0100.txt: pixel index outside"):
        read_point_cloud_depth(tmp_path / "pcd0100.txt")
    (tmp_path / "pcd0101.txt").write_text("just text\n")
    with pytest.raises(DatasetError, match="pcd0101.txt: no DATA line"):
        read_point_cloud_depth(tmp_path / "pcd0101.txt")


def test_missing_depth_and_metadata_fall_back_with_notes(cornell_copy):
    (cornell_copy / "z.txt").unlink()
    (cornell_copy / "backgroundMapping.txt").unlink()
    (cornell_copy / "01" / "pcd0106d.tiff").unlink()
    dataset = read_cornell(cornell_copy)
    assert any("z.txt not found" in note for note in dataset.notes)
    assert any("backgroundMapping.txt not found" in note for note in dataset.notes)
    assert [e.object_id for e in dataset.entries] == dataset.sample_ids
    sample = dataset[dataset.sample_ids.index("0106")]
    assert sample.depth is None and sample.background is None
    assert dataset.summary()["samples_with_depth"] == SMALL_SYNTHETIC.images - 1


def test_images_missing_from_z_txt_are_skipped(cornell_copy):
    z = cornell_copy / "z.txt"
    z.write_text("".join(line + "\n" for line in z.read_text().splitlines() if not line.startswith("0107")))
    dataset = read_cornell(cornell_copy)
    assert "0107" not in dataset.sample_ids
    assert "image 0107 is missing" in dataset.skipped[0].reason


def test_labelme_mask_overrides_the_generated_one(cornell_copy):
    polygon = [[300, 200], [340, 200], [340, 260], [300, 260]]
    (cornell_copy / "01" / "pcd0100r.json").write_text(
        json.dumps(
            {
                "imageHeight": 480,
                "imageWidth": 640,
                "shapes": [{"label": "object", "points": polygon, "shape_type": "polygon"}],
            }
        )
    )
    sample = read_cornell(cornell_copy)[0]
    assert sample.mask[230, 320] and not sample.mask[100, 100]
    assert sample.mask.sum() == pytest.approx(41 * 61, rel=0.01)


def test_real_cornell_frames(cornell_frames, tmp_path):
    """Two real Cornell frames with rectangles drawn by ivalab's tool, laid out as Cornell files."""
    for image_id in ("0100", "0101"):
        shutil.copy2(cornell_frames / "Images" / f"pcd{image_id}r.png", tmp_path / f"pcd{image_id}r.png")
        shutil.copy2(
            cornell_frames / "Annotations" / f"pcd{image_id}r_annotations.txt", tmp_path / f"pcd{image_id}cpos.txt"
        )
    dataset = read_cornell(tmp_path)
    assert dataset.sample_ids == ["0100", "0101"]
    for sample in dataset:
        assert sample.rgb.shape == (480, 640, 3) and sample.depth is None and sample.mask is None
        assert len(sample.grasps) == 3
        for grasp in sample.grasps:
            # A remote control on white paper: rectangles tens of pixels, centred near the frame's middle.
            assert 20 < grasp.w < 120 and 10 < grasp.h < 60
            assert 150 < grasp.x < 500 and 150 < grasp.y < 400
            # The object (darker than the paper) is under the rectangle's centre.
            assert sample.rgb[int(grasp.y), int(grasp.x)].mean() < sample.rgb[20, 20].mean()
