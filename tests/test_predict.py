"""The pipeline on a user's images: `maskgd.Pipeline`, `maskgd predict`, and the served `maskgd` model."""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import time
import urllib.request
from dataclasses import asdict, replace
from pathlib import Path
from types import SimpleNamespace

import cv2
import lightning as L
import mlflow
import numpy as np
import pandas as pd
import pytest
import torch
from torch import nn

from maskgd import Pipeline
from maskgd.augment import ViewConfig, grasp_in_frame, view_image, wider_framing
from maskgd.cli import main as cli
from maskgd.data import DatasetError, read_cornell
from maskgd.data.images import read_depth, read_rgb, write_depth
from maskgd.masks import object_masks, whiten
from maskgd.models import to_tensor
from maskgd.models.detector import DetectorConfig, build_detector, decode_detections
from maskgd.models.opening import OpeningCheckConfig
from maskgd.models.segmenter import Segmenter, SegmenterConfig
from maskgd.pipeline import BUNDLE, PipelineError, crop_for_scale, parse_crop, parse_target
from maskgd.serving import MaskGDModel, decode_image, encode_depth, encode_image, log_pipeline_model
from maskgd.tracking import GRASP, PIPELINE, register_pytorch_model, use_store
from maskgd.training.grasping import GraspLitModule
from maskgd.training.segmentation import SegmenterLitModule
from test_detector import TINY

VIEW = ViewConfig(crop=320, size=64)
TINY_SEGMENTER = {"encoder": "vgg11", "width": 0.125, "decoder_channels": (8, 8, 16, 16)}


class ForegroundSegmenter(nn.Module):
    """A stand-in segmenter with a known answer: pixels far from the frame's border colour."""

    def predict_masks(self, images: torch.Tensor) -> torch.Tensor:
        border = torch.cat([images[..., 0, :], images[..., -1, :]], dim=-1).median(dim=-1).values
        return (images - border[..., None, None]).abs().sum(1) > 0.25


def tiny_detector() -> nn.Module:
    torch.manual_seed(0)
    return build_detector(DetectorConfig(**TINY)).eval()


def scene(discs: list[tuple[int, int, int]], size=(480, 640)) -> np.ndarray:
    """A grey table with dark discs ``(x, y, radius)``."""
    rgb = np.full((*size, 3), 170, np.uint8)
    for x, y, radius in discs:
        cv2.circle(rgb, (x, y), radius, (40, 60, 160), -1)
    return rgb


@pytest.fixture(scope="module")
def pipeline() -> Pipeline:
    return Pipeline(ForegroundSegmenter(), tiny_detector(), VIEW, angle_bins=19)


def test_grasps_come_back_in_the_input_frame(pipeline):
    rgb = scene([(320, 240, 40)])
    prediction = pipeline.predict(rgb, top_k=3)
    (found,) = prediction.objects
    assert found.target and (prediction.width, prediction.height) == (640, 480)
    true_mask = scene([(320, 240, 40)])[..., 0] < 100
    assert np.logical_and(found.mask, true_mask).sum() / np.logical_or(found.mask, true_mask).sum() > 0.9
    x0, y0, x1, y1 = found.bbox
    assert abs(x0 - 280) <= 6 and abs(x1 - 360) <= 6 and abs(y0 - 200) <= 6 and abs(y1 - 280) <= 6

    # The same detections by hand: the view, whitened with the object's mask, then scaled back.
    image, _, (left, top, side) = view_image(rgb, None, VIEW)
    view_mask = ForegroundSegmenter().predict_masks(to_tensor(image)[None])[0].numpy()
    with torch.no_grad():
        (detection,) = pipeline.detect([to_tensor(whiten(image, view_mask))])
    expected = decode_detections(detection)[:3]
    assert len(found.grasps) == len(expected) > 0
    scale = side / VIEW.size
    for got, want in zip(found.grasps, expected, strict=True):
        assert got.grasp.x == pytest.approx(left + want.grasp.x * scale)
        assert got.grasp.y == pytest.approx(top + want.grasp.y * scale)
        assert (got.grasp.w, got.grasp.h) == pytest.approx((want.grasp.w * scale, want.grasp.h * scale))
        assert got.grasp.theta == want.grasp.theta and got.score == want.score
    assert prediction.best == found.grasps[0]


def test_an_object_larger_than_the_training_objects_is_seen_again_in_a_wider_view(pipeline):
    rgb = scene([(300, 250, 80), (420, 150, 20)])  # in the 64-px view: sizes 28 and 7
    wide = Pipeline(pipeline.segmenter, pipeline.detector, replace(VIEW, largest_object=20.0), angle_bins=19)
    seen, again = pipeline.predict(rgb, target="all"), wide.predict(rgb, target="all")
    # The masks are the first view's; the small object's grasps are the same.
    for one, other in zip(seen.objects, again.objects, strict=True):
        np.testing.assert_array_equal(one.mask, other.mask)
    assert seen.objects[1].grasps == again.objects[1].grasps
    # The large one's are the detector's on the wider square of the frame centred on it, whitened there.
    image, _, box = view_image(rgb, None, VIEW)
    view_mask = ForegroundSegmenter().predict_masks(to_tensor(image)[None])[0].numpy()
    square = wider_framing(box, object_masks(view_mask)[0], wide.view, rgb.shape[:2])
    assert square[2] > box[2]
    wider, _, _ = view_image(rgb, None, VIEW, square)
    mask = object_masks(ForegroundSegmenter().predict_masks(to_tensor(wider)[None])[0].numpy())[0]
    with torch.no_grad():
        (detection,) = pipeline.detect([to_tensor(whiten(wider, mask))])
    expected = [grasp_in_frame(g.grasp, square, VIEW.size).as_tuple() for g in decode_detections(detection)[:5]]
    got = [g.grasp.as_tuple() for g in again.objects[0].grasps]
    np.testing.assert_allclose(got, expected, rtol=1e-5)  # detected in one batch with the other object
    assert got != [g.grasp.as_tuple() for g in seen.objects[0].grasps]


def test_the_target_is_chosen_by_index_pixel_size_or_place(pipeline):
    rgb = scene([(250, 200, 22), (390, 250, 35), (320, 330, 15)])  # three objects, apart
    everything = pipeline.predict(rgb)
    assert [o.target for o in everything.objects] == [True, True, True]
    areas = [o.area for o in everything.objects]
    assert areas == sorted(areas, reverse=True)  # index 0 is the largest
    largest = pipeline.predict(rgb, target="largest")
    assert [o.target for o in largest.objects] == [True, False, False]
    assert all(not o.grasps for o in largest.objects[1:])
    # The object nearest the view's middle (the frame's centred square), not the largest, at its side.
    aside = scene([(440, 240, 35), (330, 250, 15)])
    assert [o.target for o in pipeline.predict(aside, target="central").objects] == [False, True]
    assert [o.target for o in pipeline.predict(aside, target="largest").objects] == [True, False]
    on_small = pipeline.predict(rgb, target=(320, 330))
    assert [o.target for o in on_small.objects] == [False, False, True]
    assert pipeline.predict(rgb, target=1).objects[1].target
    nowhere = pipeline.predict(rgb, target=(20, 20))
    assert not any(o.target for o in nowhere.objects) and nowhere.best is None and "no object at" in nowhere.note
    assert "no object 7" in pipeline.predict(rgb, target=7).note
    assert pipeline.predict(np.full((480, 640, 3), 170, np.uint8)).to_dict()["note"] == "no object found"


def test_targets_parse_from_text():
    assert [parse_target(t) for t in ("all", "central", "largest")] == ["all", "central", "largest"]
    assert parse_target("2") == 2 and parse_target("12.5, 40") == (12.5, 40.0)
    with pytest.raises(PipelineError, match="expected all, central, largest"):
        parse_target("biggest")


def test_bad_input_is_refused_with_a_reason(pipeline):
    rgb = scene([(320, 240, 40)])
    with pytest.raises(PipelineError, match="empty"):
        pipeline.predict(np.zeros((0, 0, 3), np.uint8))
    with pytest.raises(PipelineError, match="RGB image"):
        pipeline.predict(rgb[..., 0])
    with pytest.raises(PipelineError, match="depth map is 320x240, the image 640x480"):
        pipeline.predict(rgb, depth=np.ones((240, 320), np.float32))
    rgd = Pipeline(ForegroundSegmenter(), pipeline.detector, ViewConfig(input="rgd"), 19)
    with pytest.raises(PipelineError, match="RGD"):
        rgd.predict(rgb)
    height_reading = Segmenter(SegmenterConfig(**TINY_SEGMENTER, inputs="rgbh"))
    with pytest.raises(PipelineError, match="reads height above the table: give the depth map"):
        Pipeline(height_reading, pipeline.detector, VIEW, 19).predict(rgb)
    depth = np.full((480, 640), 0.7, np.float32)
    assert Pipeline(height_reading, pipeline.detector, VIEW, 19).predict(rgb, depth).width == 640
    # A colour camera's frame: asked for, the objects found by colour; trained on blank heights too, by itself.
    assert Pipeline(height_reading, pipeline.detector, VIEW, 19).predict(rgb, colour_only=True).width == 640
    also_blank = Segmenter(SegmenterConfig(**TINY_SEGMENTER, inputs="rgbh", height_dropout=0.2))
    assert Pipeline(also_blank, pipeline.detector, VIEW, 19).predict(rgb).width == 640
    with pytest.raises(PipelineError, match="median is 700: depth is read in metres"):
        pipeline.predict(rgb, depth=depth * 1000)  # millimetres
    halves = np.full((480, 640), 5.0, np.float32)
    halves[:, 320:] = 16.0  # an even count split at the bound: the middle pair's mean, 10.5 m, decides
    with pytest.raises(PipelineError, match="median is 10.5"):
        pipeline.predict(rgb, depth=halves)
    halves[:, 320:] = 14.0  # 9.5 m: in metres
    assert pipeline.predict(rgb, depth=halves).width == 640
    with pytest.raises(PipelineError, match="holds no depth"):
        pipeline.predict(rgb, depth=np.full((480, 640), np.nan, np.float32))


def test_any_frame_size_works(pipeline):
    for shape in ((300, 300), (720, 1280), (480, 360)):
        height, width = shape
        rgb = scene([(width // 2, height // 2, 30)], size=shape)
        prediction = pipeline.predict(rgb)
        assert (prediction.width, prediction.height) == (width, height)
        assert prediction.objects and prediction.objects[0].mask.shape == shape


def test_another_camera_framed_by_crop_gives_the_same_grasps_in_its_own_pixels(pipeline, synthetic_root):
    # A frame of the training camera, seen by a camera with twice the resolution and a wider view:
    # scaled by 2 and padded. Framed with crop (or scale), the view is the same, so the grasps are
    # the same, mapped exactly into the other camera's pixels.
    rgb = next(iter(read_cornell(synthetic_root))).rgb
    pad_left, pad_top = 70, 38
    big = cv2.resize(rgb, None, fx=2, fy=2, interpolation=cv2.INTER_NEAREST)
    big = cv2.copyMakeBorder(big, pad_top, 50, pad_left, 90, cv2.BORDER_CONSTANT, value=(128, 128, 128))
    left, top, side = 160, 80, 320  # the training view's crop of the 640x480 frame
    box = (pad_left + 2 * left, pad_top + 2 * top, 2 * side)
    seen, framed = pipeline.predict(rgb, top_k=5), pipeline.predict(big, top_k=5, crop=box)
    pairs = [
        (a, b)
        for one, other in zip(seen.objects, framed.objects, strict=True)
        for a, b in zip(one.grasps, other.grasps, strict=True)
    ]
    assert len(seen.objects) == len(framed.objects) > 0 and pairs
    for near, far in pairs:
        assert far.grasp.x == pytest.approx(pad_left + 2 * near.grasp.x)
        assert far.grasp.y == pytest.approx(pad_top + 2 * near.grasp.y)
        assert (far.grasp.w, far.grasp.h) == pytest.approx((2 * near.grasp.w, 2 * near.grasp.h))
        assert far.grasp.theta == near.grasp.theta and far.score == pytest.approx(near.score)
    # Unpadded, a centred crop of twice the side is the same framing, and so is a scale of 2.
    centred = cv2.resize(rgb, None, fx=2, fy=2, interpolation=cv2.INTER_NEAREST)
    by_scale = pipeline.predict(centred, crop=crop_for_scale(pipeline.view, 2.0))
    assert by_scale.best.grasp.x == pytest.approx(2 * seen.best.grasp.x)
    with pytest.raises(PipelineError, match="does not lie inside the 1440x1048 frame"):
        pipeline.predict(big, crop=(1000, 0, 640))
    with pytest.raises(PipelineError, match="crop side 1280 is larger than the 640x480 frame"):
        pipeline.predict(rgb, crop=crop_for_scale(pipeline.view, 4.0))  # a scale the frame cannot give


def test_crops_parse_from_text():
    assert parse_crop("640") == 640 and parse_crop("10, 20, 300") == (10, 20, 300) and parse_crop(None) is None
    for bad in ("big", "1,2", "1.5"):
        with pytest.raises(PipelineError, match="expected SIDE or LEFT,TOP,SIDE"):
            parse_crop(bad)


@pytest.fixture(scope="module")
def bundle(tmp_path_factory) -> Path:
    """A saved pipeline of tiny real (untrained) models."""
    torch.manual_seed(0)
    segmenter = Segmenter(SegmenterConfig(**TINY_SEGMENTER))
    return Pipeline(segmenter, tiny_detector(), VIEW, 19).save(tmp_path_factory.mktemp("bundle") / "pipeline")


def test_a_saved_pipeline_loads_back_and_predicts_the_same(tmp_path, synthetic_root):
    """The loaded bundle answers as the pipeline that was saved, grasp for grasp, and holds its very
    weights: fails where saving or loading drops a weight or a setting (a detector built afresh on
    load, a view of another size), which two loads of one bundle, compared with each other, cannot."""
    torch.manual_seed(0)
    segmenter = Segmenter(SegmenterConfig(**TINY_SEGMENTER))
    with torch.no_grad():
        segmenter.heads[0].bias.fill_(10.0)  # untrained, it finds nothing; so, one object: the whole view
    saved = Pipeline(segmenter, tiny_detector(), VIEW, 19)
    loaded = Pipeline.load(saved.save(tmp_path / "pipeline"))
    sample = next(iter(read_cornell(synthetic_root)))
    expected = saved.predict(sample.rgb).to_dict()
    assert [len(o["grasps"]) for o in expected["objects"]] == [5]  # grasps to compare
    assert loaded.predict(sample.rgb).to_dict() == expected
    for before, after in ((saved.segmenter, loaded.segmenter), (saved.detector, loaded.detector)):
        weights = after.state_dict()
        assert all(torch.equal(value, weights[name]) for name, value in before.state_dict().items())
    with pytest.raises(PipelineError, match="not a readable pipeline bundle"):
        Pipeline.load(tmp_path)


def test_a_bundle_keeps_its_turns_and_opening_check(bundle, tmp_path):
    loaded = Pipeline.load(bundle)
    opening = OpeningCheckConfig(weight=0.3, finger_margin=2.5, jaw_share=0.75)
    saved = Pipeline(loaded.segmenter, loaded.detector, loaded.view, 19, turns=3, opening=opening).save(tmp_path / "p")
    again = Pipeline.load(saved)
    assert again.turns == again.detect.detector.turns == 3
    assert again.opening == again.detect.config == opening
    assert again.with_turns(2).opening == opening
    settings = json.loads((saved / BUNDLE).read_text())
    del settings["turns"], settings["opening_check"]  # a bundle from before both: one look, no check
    (saved / BUNDLE).write_text(json.dumps(settings))
    assert Pipeline.load(saved).turns == 1 and Pipeline.load(saved).opening.weight == 0


@pytest.mark.parametrize(
    ("change", "complaint"),
    [
        ({"opening_check": {"weight": -1.0}}, "weight and finger_margin must be >= 0"),
        ({"opening_check": {"width": 3}}, "width"),
        ({"view": None}, "view"),
        ({"angle_bins": None}, "angle_bins"),
    ],
    ids=["bad-value", "unknown-key", "missing-view", "missing-bins"],
)
def test_a_bundle_with_broken_settings_is_refused_naming_its_file(bundle, tmp_path, change, complaint):
    broken = tmp_path / "broken"
    shutil.copytree(bundle, broken)
    settings = json.loads((broken / BUNDLE).read_text())
    for key, value in change.items():
        if value is None:
            del settings[key]
        else:
            settings[key] = value
    (broken / BUNDLE).write_text(json.dumps(settings))
    with pytest.raises(PipelineError, match=f"{broken / BUNDLE}: not the settings of a pipeline .*{complaint}"):
        Pipeline.load(broken)


def one_step_checkpoint(module: L.LightningModule, batch, path: Path) -> Path:
    trainer = L.Trainer(max_steps=1, logger=False, enable_checkpointing=False, enable_progress_bar=False)
    trainer.fit(module, torch.utils.data.DataLoader([batch], batch_size=None))
    trainer.save_checkpoint(path)
    return path


def test_checkpoints_of_the_training_stages_make_a_pipeline(tmp_path, synthetic_root):
    image = torch.rand(3, 64, 64)
    target = {"boxes": torch.tensor([[10.0, 20, 40, 30]]), "labels": torch.tensor([4])}
    grasping = GraspLitModule(model=TINY, view=asdict(VIEW))
    detector = one_step_checkpoint(grasping, ([image], [target], [0]), tmp_path / "grasp.ckpt")
    segmenting = SegmenterLitModule(model=TINY_SEGMENTER)
    segmenter = one_step_checkpoint(segmenting, (image[None], torch.ones(1, 1, 64, 64)), tmp_path / "seg.ckpt")
    pipeline = Pipeline.from_checkpoints(segmenter, detector)
    assert pipeline.view == VIEW and pipeline.angle_bins == 19
    assert pipeline.predict(next(iter(read_cornell(synthetic_root))).rgb).width == 640

    half = tmp_path / "half.ckpt"
    half.write_bytes(detector.read_bytes()[:1000])  # a checkpoint cut short when the copy died
    with pytest.raises(ValueError, match="half.ckpt: not a readable GraspLitModule checkpoint"):
        Pipeline.from_checkpoints(segmenter, half)
    with pytest.raises(ValueError, match="no checkpoint here"):
        Pipeline.from_checkpoints(tmp_path / "missing", detector)


def test_predict_command_reports_each_image_and_draws_overlays(bundle, synthetic_root, tmp_path, capsys):
    good = sorted(synthetic_root.rglob("pcd*r.png"))[:2]
    not_an_image = tmp_path / "notes.png"
    not_an_image.write_text("not a picture")
    empty = tmp_path / "empty.png"
    empty.write_bytes(b"")
    out = tmp_path / "grasps.json"
    status = cli(
        ["predict", *map(str, [good[0], not_an_image, empty, good[1]]), "--model", str(bundle), "--out", str(out),
         "--overlay", str(tmp_path / "overlays"), "--target", "largest"]
    )  # fmt: skip
    assert status == 1  # some images failed ...
    images = json.loads(out.read_text())["images"]
    assert [("error" in entry) for entry in images] == [False, True, True, False]  # ... and the others did not
    assert str(not_an_image) in images[1]["error"] and str(empty) in images[2]["error"]
    assert str(not_an_image) in capsys.readouterr().err
    for entry in (images[0], images[3]):
        assert entry["width"] == 640 and entry["height"] == 480
        for found in entry["objects"]:
            assert set(found) == {"index", "area", "bbox", "target", "grasps"}
            for grasp in found["grasps"]:
                assert set(grasp) == {"x", "y", "theta", "w", "h", "score"}
    assert sorted(p.name for p in (tmp_path / "overlays").iterdir()) == sorted(f"{p.stem}_grasps.png" for p in good)

    assert cli(["predict", str(good[0]), "--model", str(bundle)]) == 0
    assert json.loads(capsys.readouterr().out)["images"][0]["image"] == str(good[0])
    # --turns: the saved models, looking in four quarter turns.
    assert cli(["predict", str(good[0]), "--model", str(bundle), "--turns", "4"]) == 0
    four = Pipeline.load(bundle).with_turns(4).predict(read_rgb(good[0])).to_dict()
    assert json.loads(capsys.readouterr().out)["images"][0]["objects"] == json.loads(json.dumps(four))["objects"]


def test_predict_command_refuses_a_missing_model_or_a_mismatched_depth(bundle, synthetic_root, tmp_path, capsys):
    image = sorted(synthetic_root.rglob("pcd*r.png"))[0]
    assert cli(["predict", str(image), "--model", str(tmp_path / "nowhere")]) == 1
    assert "nowhere: not a registry URI" in capsys.readouterr().err
    assert cli(["predict", str(image), "--model", "models:/maskgd@champion", "--root", str(tmp_path)]) == 1
    assert "models:/maskgd@champion: not found in the registry" in capsys.readouterr().err
    depth = tmp_path / "small_depth.tiff"
    write_depth(depth, np.ones((100, 100), np.float32))
    assert cli(["predict", str(image), "--depth", str(depth), "--model", str(bundle)]) == 1
    assert "depth map is 100x100, the image 640x480" in capsys.readouterr().err
    assert cli(["predict", str(image), str(image), "--depth", str(depth), "--model", str(bundle)]) == 2
    millimetres = tmp_path / "camera_depth.png"
    cv2.imwrite(str(millimetres), np.full((480, 640), 700, np.uint16))
    assert cli(["predict", str(image), "--depth", str(millimetres), "--model", str(bundle)]) == 1
    assert "camera_depth.png: uint16 depth, in the camera's units" in capsys.readouterr().err
    out = tmp_path / "grasps.json"
    command = ["predict", str(image), "--depth", str(millimetres), "--model", str(bundle), "--out", str(out)]
    assert cli([*command, "--depth-scale", "0.001"]) == 0  # 700 mm: 0.7 m, as a float TIFF would say


def test_predict_command_finds_a_colour_cameras_objects_by_colour_only_when_asked(synthetic_root, tmp_path, capsys):
    torch.manual_seed(0)
    height_reading = Segmenter(SegmenterConfig(**TINY_SEGMENTER, inputs="rgbh"))
    bundle = Pipeline(height_reading, tiny_detector(), VIEW, 19).save(tmp_path / "pipeline")
    image = sorted(synthetic_root.rglob("pcd*r.png"))[0]
    assert cli(["predict", str(image), "--model", str(bundle)]) == 1
    assert "reads height above the table: give the depth map too" in capsys.readouterr().err
    out = tmp_path / "grasps.json"
    assert cli(["predict", str(image), "--model", str(bundle), "--colour-only", "--out", str(out)]) == 0
    assert json.loads(out.read_text())["images"][0]["width"] == 640


def test_the_served_model_finds_objects_by_colour_only_for_a_request_that_asks(tmp_path):
    torch.manual_seed(0)
    height_reading = Segmenter(SegmenterConfig(**TINY_SEGMENTER, inputs="rgbh"))
    model = MaskGDModel()
    bundle = Pipeline(height_reading, tiny_detector(), VIEW, 19).save(tmp_path / "pipeline")
    model.load_context(SimpleNamespace(artifacts={"pipeline": str(bundle)}))
    image = encode_image(scene([(320, 240, 40)]))
    # Rows of one request: a field some leave out is NaN in the others.
    rows = pd.DataFrame([{"image": image}, {"image": image, "colour_only": True}])
    refused, answered = model.predict(None, rows)
    assert "reads height above the table" in refused["error"] and answered["width"] == 640


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_cameras_integer_depth_reads_in_metres_only_with_its_scale(tmp_path):
    path = tmp_path / "camera_depth.png"
    cv2.imwrite(str(path), np.array([[700, 0], [1234, 65535]], np.uint16))
    np.testing.assert_array_equal(read_depth(path, 0.001), np.array([[0.7, 0], [1.234, 65.535]], np.float32))
    with pytest.raises(DatasetError, match="camera_depth.png: uint16 depth, in the camera's units"):
        read_depth(path)


def test_a_depth_map_travels_as_a_base64_tiff_unchanged():
    depth = np.random.default_rng(0).uniform(0.5, 1.2, (48, 64)).astype(np.float32)
    depth[3, 5] = 0.0  # a hole stays a hole
    np.testing.assert_array_equal(decode_image(encode_depth(depth), "depth"), depth)


def registered_champion(bundle: Path, mlflow_root: Path, synthetic_root: Path):
    """The pipeline bundle logged and registered as `maskgd` version 1, the champion; the MLflow client,
    two request rows (a synthetic frame, and bytes that are no image) and what the pipeline answers the first."""
    use_store(mlflow_root)
    with mlflow.start_run():
        log_pipeline_model(Pipeline.load(bundle), PIPELINE)
    client = use_store(mlflow_root)
    client.set_registered_model_alias(PIPELINE, "champion", "1")
    rgb = next(iter(read_cornell(synthetic_root))).rgb
    rows = [{"image": encode_image(rgb), "target": "largest"}, {"image": "bm90IGFuIGltYWdl", "target": "all"}]
    return client, rows, Pipeline.load(bundle).predict(rgb, target="largest").to_dict()


def test_the_registered_pipeline_predicts_from_the_registry(bundle, mlflow_root, synthetic_root):
    """`models:/maskgd@champion` loads as MLflow's pyfunc and answers as the pipeline does, a bad row
    with its reason; a registered model that is not a pipeline is refused by name."""
    _, rows, expected = registered_champion(bundle, mlflow_root, synthetic_root)
    answer = mlflow.pyfunc.load_model("models:/maskgd@champion").predict(rows)
    assert answer[0] == expected
    assert answer[1] == {"error": "image: not a readable image file"}

    with mlflow.start_run() as run:
        pass
    register_pytorch_model(mlflow_root, run.info.run_id, tiny_detector(), GRASP)
    with pytest.raises(PipelineError, match="not a maskgd pipeline model"):
        Pipeline.from_registry(f"models:/{GRASP}/1", mlflow_root)


@pytest.mark.slow  # 20-32 s: `mlflow models serve` starting its own Python; the pyfunc it serves is tested above
def test_the_registered_pipeline_is_served_over_http(bundle, mlflow_root, synthetic_root, tmp_path):
    client, rows, expected = registered_champion(bundle, mlflow_root, synthetic_root)
    port = free_port()
    env = os.environ | {
        "MLFLOW_TRACKING_URI": client.tracking_uri,
        "MLFLOW_DISABLE_TELEMETRY": "true",
        "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}",  # the server runs uvicorn
    }
    mlflow_cli = [sys.executable, "-m", "mlflow", "models", "serve", "-m", "models:/maskgd@champion"]
    log = (tmp_path / "serve.log").open("w")
    server = subprocess.Popen(
        [*mlflow_cli, "--env-manager", "local", "--host", "127.0.0.1", "--port", str(port)],
        env=env, stdout=log, stderr=subprocess.STDOUT,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 300  # a bound on a loaded machine; the wait itself is on /ping
        while True:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/ping", timeout=2):
                    break
            except OSError:
                assert server.poll() is None, (tmp_path / "serve.log").read_text()
                assert time.monotonic() < deadline, "the model server did not start"
                time.sleep(0.5)
        request = urllib.request.Request(
            f"http://127.0.0.1:{port}/invocations",
            data=json.dumps({"dataframe_records": rows}).encode(),
            headers={"Content-Type": "application/json"},
        )
        with urllib.request.urlopen(request, timeout=60) as response:
            answer = json.loads(response.read())["predictions"]
    finally:
        server.terminate()
        server.wait(timeout=30)
    assert answer[0] == expected
    assert answer[1] == {"error": "image: not a readable image file"}
