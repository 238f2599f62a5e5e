"""The README's figures and picture: its results table is what the committed metrics give, and the
picture script draws a pipeline's answer on real and synthetic frames."""

from __future__ import annotations

import importlib.util
import json
import shutil
import sys
from dataclasses import asdict, replace
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from torch import nn

from maskgd.augment import ViewConfig
from maskgd.grasp import Grasp
from maskgd.models.detector import DetectorConfig, build_detector
from maskgd.overlays import JAW_COLOUR, PREDICTED_COLOUR
from maskgd.pipeline import Pipeline
from maskgd.prediction import ScoredGrasp
from maskgd.splits import Split

REPO = Path(__file__).resolve().parents[1]


def load_script(name: str):
    """A script of docs/ as a module (docs/ is not a package)."""
    spec = importlib.util.spec_from_file_location(name, REPO / "docs" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


render_figures = load_script("render_figures")


def test_the_docs_figures_are_what_the_committed_metrics_give():
    rendered = render_figures.render_files(REPO)
    assert {path.relative_to(REPO).as_posix() for path in rendered} == {"README.md", "docs/benchmarks.md"}
    for path, (text, wanted) in rendered.items():
        assert wanted == text, f"{path}: stale figures, run python docs/render_figures.py"
    assert render_figures.main(["--check"]) == 0


def test_a_stale_figure_fails_the_check(tmp_path):
    shutil.copytree(REPO / "metrics", tmp_path / "metrics")
    metrics = json.loads((tmp_path / "metrics" / "evaluate.json").read_text())
    (tmp_path / "README.md").write_text((REPO / "README.md").read_text())
    assert render_figures.main(["--root", str(tmp_path), "--check"]) == 0
    metrics["fps"] = 5.2  # a figure the metrics no longer give
    (tmp_path / "metrics" / "evaluate.json").write_text(json.dumps(metrics))
    assert render_figures.main(["--root", str(tmp_path), "--check"]) == 1
    assert render_figures.main(["--root", str(tmp_path)]) == 0  # rewritten ...
    assert "5.2 images/s" in (tmp_path / "README.md").read_text()
    assert render_figures.main(["--root", str(tmp_path), "--check"]) == 0  # ... and current again


def test_the_benchmarks_page_is_checked_too(tmp_path):
    shutil.copytree(REPO / "metrics", tmp_path / "metrics")
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "benchmarks.md").write_text((REPO / "docs" / "benchmarks.md").read_text())
    assert render_figures.main(["--root", str(tmp_path), "--check"]) == 0
    training = json.loads((tmp_path / "metrics" / "train_segmenter.json").read_text())
    training["val_iou"] = 0.5
    (tmp_path / "metrics" / "train_segmenter.json").write_text(json.dumps(training))
    assert render_figures.main(["--root", str(tmp_path), "--check"]) == 1
    render_figures.main(["--root", str(tmp_path)])
    assert "the segmenter's IoU 0.500 after" in (tmp_path / "docs" / "benchmarks.md").read_text()


def test_figures_are_printed_as_the_report_prints_them():
    block = {"maskgd": 0.5625, "ci95": {"maskgd": [0.45, 1.0]}, "heuristic": 0.7143}
    assert render_figures.with_interval(block, "maskgd") == "56.2 (45.0-100)"
    assert render_figures.with_interval(block, "heuristic") == "71.4"  # no interval: the figure alone
    assert render_figures.with_interval(block, "whole_image") == "-"  # not measured


def test_each_real_frame_set_gets_its_column_and_a_skipped_one_its_reason():
    metrics = render_figures.load_metrics(REPO)
    evaluate, segment = metrics["evaluate"], metrics["segment"]
    jacquard = {"maskgd": 0.8, "heuristic_gt_mask": 0.7, "images": 10, "objects": 3, "path": "x/jacquard_samples"}
    cornell = {"skipped": "../shared/realdata/cornell: not found"}
    real = {"jacquard": jacquard, "cornell": cornell}
    table = render_figures.render_table(evaluate | {"real_frames": real}, segment)
    assert "real Jacquard frames, zero-shot (10 frames, 3 objects)" in table
    assert "Real frames skipped: Cornell: ../shared/realdata/cornell: not found." in table
    targets = render_figures.render_targets(evaluate | {"real_frames": real}, segment, {})
    assert "| zero-shot Jacquard frames: Mask-GD >= 80%, above the heuristic on true masks (issue 27) | 80.0" in targets
    without = {k: v for k, v in evaluate.items() if k != "real_frames"}
    assert "zero-shot" not in render_figures.render_table(without, {})


def test_a_real_frame_set_without_true_masks_has_no_true_mask_figures():
    metrics = render_figures.load_metrics(REPO)
    evaluate, segment = metrics["evaluate"], metrics["segment"]
    cornell = {
        "maskgd": 0.5,
        "whole_image": 0.25,
        "heuristic": 0.75,
        "ci95": {"maskgd": [0.3, 0.7]},
        "differences": {"maskgd-whole_image": [0.25, 0.0, 0.5]},
        "images": 41,
        "objects": 11,
        "segmentation_iou": None,
        "true_masks": "absent: no true-mask rows, no segmentation IoU",
        "mask_area_fraction": 0.0812,
        "object_grouping": "data/real_frames/cornell_01_objects.csv",
        "role": "test",
    }
    real = evaluate["real_frames"] | {"cornell": cornell}
    table = render_figures.render_table(evaluate | {"real_frames": real}, segment)
    header, _, *rows = table.splitlines()
    titles = [cell.strip() for cell in header.strip("|").split("|")]
    column = titles.index("real Cornell frames, zero-shot (41 frames, 11 objects)")
    assert titles[column - 1].startswith("real Jacquard frames")  # beside the Jacquard one
    cells = {row.split("|")[1].strip(): row.split("|")[column + 1].strip() for row in rows if row.startswith("|")}
    assert cells["**Mask-GD** (predicted masks)"] == "**50.0** (30.0-70.0)"
    assert cells["Mask-GD with true masks (upper bound)"] == cells["principal-axis heuristic, true masks"] == "-"
    assert cells["segmenter's mask IoU"] == "-"
    flat = " ".join(table.split())
    assert "the Cornell frames +25.0 (+0.0 to +50.0)" in flat
    assert "The Cornell frames have no true masks" in flat and "8.1% of the view" in flat
    targets = render_figures.render_targets(evaluate | {"real_frames": real}, segment, {})
    assert "Cornell frames: mask IoU" not in targets  # no IoU to hold to a target
    # Issue 27's target: 70%, and 10 points above the heuristic on the same predicted masks.
    assert "| 50.0 (30.0-70.0) against 75.0 | **not met** |" in targets
    for maskgd, verdict in ((0.85, "**met**"), (0.8, "**not met**")):
        moved = evaluate | {"real_frames": real | {"cornell": cornell | {"maskgd": maskgd}}}
        assert f"against 75.0 | {verdict} |" in render_figures.render_targets(moved, segment, {})


def test_a_target_is_met_or_not_by_the_figure():
    evaluate = render_figures.load_metrics(REPO)["evaluate"]
    slow, fast = evaluate | {"fps": 9.9}, evaluate | {"fps": 10.0}
    assert "| 9.9 images/s | **not met** |" in render_figures.render_targets(slow, {}, {})
    assert "| 10.0 images/s | **met** |" in render_figures.render_targets(fast, {}, {})


def test_the_markers_must_be_there_once():
    with pytest.raises(ValueError, match="marker"):
        render_figures.render("# a README without markers\n", "results", "| table |")
    first, last = render_figures.begin("results"), render_figures.end("results")
    text = f"head\n{first}\nold\n{last}\ntail\n"
    assert render_figures.render(text, "results", "new") == f"head\n{first}\nnew\n{last}\ntail\n"


# The picture.

draw_picture = load_script("draw_picture")
VIEW = ViewConfig(crop=320, size=64)


class DarkSegmenter(nn.Module):
    """A stand-in segmenter with a known answer: the dark pixels are the object."""

    def predict_masks(self, images: torch.Tensor) -> torch.Tensor:
        return images.mean(1) < 0.4


@pytest.fixture(scope="module")
def pipeline() -> Pipeline:
    torch.manual_seed(0)
    config = DetectorConfig(depth=18, image_size=64, anchor_sizes=[8, 16, 32], rpn_post_nms_top_n_test=20)
    return Pipeline(DarkSegmenter(), build_detector(config).eval(), VIEW, angle_bins=19)


def bar_frame(crop: int | None = None, size=(480, 640)) -> draw_picture.Frame:
    rgb = np.full((*size, 3), 200, np.uint8)
    cy, cx = size[0] // 2, size[1] // 2
    cv2.rectangle(rgb, (cx - 60, cy - 15), (cx + 60, cy + 15), (30, 40, 90), -1)
    return draw_picture.Frame("a bar", rgb, None, [Grasp(cx, cy, 90.0, 40.0, 20.0)], crop)


def test_a_panel_draws_the_object_outline_and_the_top1_in_the_view(pipeline):
    frame = bar_frame()
    drawn = draw_picture.panel(pipeline, frame, size=120)
    assert drawn.shape == (120 + draw_picture.CAPTION, 120, 3)
    view = drawn[:120]
    assert (view == PREDICTED_COLOUR).all(-1).any()  # the target's outline
    prediction = pipeline.predict(frame.rgb, target="largest")
    if prediction.best is not None:  # an untrained detector may find none; then there is no rectangle
        assert (np.abs(view.astype(int) - JAW_COLOUR).sum(-1) < 60).any()


def test_the_prediction_is_carried_into_the_drawn_square(pipeline):
    # A pipeline answer with one target object, its mask and two grasps put in by hand.
    answer = pipeline.predict(bar_frame(size=(300, 400)).rgb, target="largest")
    mask = np.zeros((300, 400), bool)
    mask[100:200, 150:250] = True
    grasp = Grasp(200.0, 150.0, 30.0, 40.0, 20.0)
    scored = (ScoredGrasp(grasp, 0.9), ScoredGrasp(Grasp(10.0, 10.0, 0.0, 5.0, 5.0), 0.2))
    prediction = draw_picture.top1_only(
        replace(answer, objects=(replace(answer.objects[0], mask=mask, grasps=scored),))
    )
    assert prediction.objects[0].grasps == (scored[0],)

    view, carried = draw_picture.framed(np.zeros((300, 400, 3), np.uint8), prediction, (100, 50, 200), size=100)
    assert view.shape == (100, 100, 3) and (carried.width, carried.height) == (100, 100)
    moved = carried.best.grasp
    assert (moved.x, moved.y, moved.w, moved.h, moved.theta) == (50.0, 50.0, 20.0, 10.0, 30.0)
    assert carried.objects[0].mask.shape == (100, 100) and carried.objects[0].mask[50, 50]
    assert draw_picture.verdict(prediction, [grasp]) == "top-1 right"
    assert draw_picture.verdict(prediction, [Grasp(200.0, 150.0, 90.0, 40.0, 20.0)]).startswith("top-1 wrong")


def test_the_picture_of_a_project_and_a_real_frame(pipeline, synthetic_root, jacquard_root, tmp_path):
    project = tmp_path / "project"
    (project / "data" / "raw").mkdir(parents=True)
    (project / "data" / "raw" / "synthetic").symlink_to(synthetic_root)
    (project / "params.yaml").write_text("datasets: {synthetic: {format: cornell}}\n")
    ids = sorted(p.name[3:7] for p in synthetic_root.rglob("pcd*r.png"))
    split = Split("joint", 0, 5, 0, ids[:8], ids[8:9], {"image_wise": ids[9:10], "object_wise": ids[10:]})
    (project / "data" / "splits" / "synthetic").mkdir(parents=True)
    (project / "data" / "splits" / "synthetic" / "split.json").write_text(split.to_json())

    synthetic = draw_picture.synthetic_frame(project)
    assert synthetic.title.startswith(f"synthetic test frame {ids[10]}") and synthetic.depth is not None
    real = draw_picture.real_frame(jacquard_root)
    assert real.crop == 1024 and real.rgb.shape[:2] == (1024, 1024) and real.grasps

    picture = draw_picture.figure(pipeline, [real, synthetic], size=180)
    assert picture.shape == (180 + draw_picture.CAPTION, 2 * 180 + 4, 3)
    out = draw_picture.write_jpeg(picture, tmp_path / "images" / "predictions.jpg")
    assert cv2.imread(str(out)).shape == picture.shape
    assert out.stat().st_size < 300 * 1024


def test_the_picture_command_on_a_trained_projects_checkpoints(synthetic_root, jacquard_root, tmp_path):
    """`python docs/draw_picture.py --project P` as the README's picture is made: the project's checkpoints,
    looking as its params.yaml evaluates them, on its first object-wise test frame and the first real frame."""
    from maskgd.training.grasping import GraspLitModule
    from maskgd.training.segmentation import SegmenterLitModule
    from test_detector import TINY
    from test_predict import TINY_SEGMENTER, one_step_checkpoint

    project = tmp_path / "project"
    image = torch.rand(3, 64, 64)
    target = {"boxes": torch.tensor([[10.0, 20, 40, 30]]), "labels": torch.tensor([4])}
    for stage, module, batch in [
        ("grasp", GraspLitModule(model=TINY, view=asdict(VIEW)), ([image], [target], [0])),
        ("segmenter", SegmenterLitModule(model=TINY_SEGMENTER), (image[None], torch.ones(1, 1, 64, 64))),
    ]:
        (project / "models" / stage).mkdir(parents=True)
        one_step_checkpoint(module, batch, project / "models" / stage / "best.ckpt")
    (project / "params.yaml").write_text(
        "datasets: {synthetic: {format: cornell}}\n"
        "evaluate: {turns: 2, opening_check: {weight: 0.2, finger_margin: 3, jaw_share: 0.5}}\n"
    )
    (project / "data" / "raw").mkdir(parents=True)
    (project / "data" / "raw" / "synthetic").symlink_to(synthetic_root)
    ids = sorted(p.name[3:7] for p in synthetic_root.rglob("pcd*r.png"))
    split = Split("joint", 0, 5, 0, ids[:8], ids[8:9], {"image_wise": ids[9:10], "object_wise": ids[10:]})
    (project / "data" / "splits" / "synthetic").mkdir(parents=True)
    (project / "data" / "splits" / "synthetic" / "split.json").write_text(split.to_json())

    pipeline = draw_picture.project_pipeline(project)
    assert pipeline.turns == 2 and pipeline.opening.weight == 0.2
    out = tmp_path / "predictions.jpg"
    args = ["--project", str(project), "--jacquard", str(jacquard_root), "--out", str(out)]
    assert draw_picture.main(args) == 0
    picture = cv2.imread(str(out))
    assert picture.shape == (draw_picture.PANEL + draw_picture.CAPTION, 2 * draw_picture.PANEL + 4, 3)
    assert out.stat().st_size < 300 * 1024
