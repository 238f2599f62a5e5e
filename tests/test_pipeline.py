"""The DVC pipeline as users run it: `dvc repro` in a copy of the repository, on tiny parameters."""

from __future__ import annotations

import json
import re
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from maskgd.baselines import principal_axis_grasp
from maskgd.cli import main as cli
from maskgd.data import read_dataset
from maskgd.data.images import read_mask, read_rgb
from maskgd.data.prepared import read_index
from maskgd.data.synthetic import SyntheticConfig, generate, read_image_families
from maskgd.evaluation import read_part
from maskgd.masks import mask_iou, whiten
from maskgd.metrics import top1_accuracy
from maskgd.models.detector import top1_predictions
from maskgd.models.opening import OpeningCheckConfig
from maskgd.pipeline import Pipeline
from maskgd.registry import promote
from maskgd.tracking import GRASP, GRASP_WHOLE_IMAGE, PIPELINE, PIPELINE_RGB_ONLY, SEGMENTER, use_store
from maskgd.training.grasping import GraspLitModule
from maskgd.training.run import load_trained
from maskgd.training.segmentation import SegmenterLitModule

from conftest import CORNELL_OFFICIAL, JACQUARD_SAMPLES, REPO, TINY_TRAINING, dvc, run, set_param, write_frame


def test_repro_builds_every_data_stage(data_project):
    manifest = json.loads((data_project / "data/raw/synthetic.manifest.json").read_text())
    assert manifest["samples"] == 10 and manifest["objects"] == 5
    quality = json.loads((data_project / "metrics/mask_label.json").read_text())
    assert quality["measured"] == 10 and quality["mean_iou"] >= 0.9
    split = json.loads((data_project / "data/splits/synthetic/split.json").read_text())
    assert split["protocol"] == "joint" and split["test"]["object_wise"] and split["train"]
    shifted = sorted(p.name for p in (data_project / "data/splits/synthetic/background_shift").rglob("pcd*r.png"))
    assert shifted == sorted(f"pcd{int(i):04d}r.png" for ids in split["test"].values() for i in ids)
    # No training or validation frame stands on the held-out family; every shifted one does.
    params = yaml.safe_load((data_project / "params.yaml").read_text())
    held_out = params["split"]["background_shift"]
    trained_on = params["datasets"]["synthetic"]["synthetic"]["backgrounds"]
    assert held_out not in trained_on
    families = read_image_families(data_project / "data/raw/synthetic")
    assert {families[i] for i in split["train"] + split["val"]} <= set(trained_on)
    shifted_families = read_image_families(data_project / "data/splits/synthetic/background_shift")
    assert set(shifted_families.values()) == {held_out}
    assert len(list((data_project / "data/splits/synthetic/multi_object").rglob("pcd*objects.json"))) == 2
    train = json.loads((data_project / "data/prepared/synthetic/train/index.json").read_text())
    assert len(train) == 2 * len(split["train"])


def test_repro_reruns_only_what_changed(project):
    """In a copy of the built project: nothing runs again until a parameter changes, then only the
    stage that reads it."""
    split = json.loads((project / "data/splits/synthetic/split.json").read_text())
    assert "didn't change" in dvc(project, "repro", "augment")
    assert not any("Running stage" in line for line in dvc(project, "repro", "augment").splitlines())
    set_param(project, "augment.copies", 3)
    rerun = dvc(project, "repro", "augment")
    assert "Running stage 'augment'" in rerun and "Running stage 'split'" not in rerun
    assert len(json.loads((project / "data/prepared/synthetic/train/index.json").read_text())) == 3 * len(
        split["train"]
    )


@pytest.mark.slow  # 2-3 minutes: six stage processes of a few seconds' work and ten of imports each
def test_repro_trains_evaluates_tracks_and_promotes(project, tmp_path):
    for key, value in TINY_TRAINING.items():
        set_param(project, key, value)
    run(["git", "-c", "user.email=t@t", "-c", "user.name=t", "commit", "-qam", "tiny training"], project)
    dvc(project, "repro", "evaluate")
    metrics = json.loads((project / "metrics/evaluate.json").read_text())
    # The default segmenter reads height: each part also as a colour camera gives it (found by colour).
    methods = {"maskgd", "maskgd_gt_mask", "maskgd_without_depth", "whole_image", "heuristic", "heuristic_gt_mask"}
    assert metrics["background_shift"].pop("family") == "stone"
    for kind in ("image_wise", "object_wise", "pooled_test", "background_shift"):
        shift = {"drop"} if kind == "background_shift" else set()
        blocks = {"ci95", "interval_over", "strict", "images", "objects", "differences"}
        assert set(metrics[kind]) == methods | blocks | shift
        assert metrics[kind]["interval_over"] == "objects"  # the views of one object are not independent
        for method in methods:
            low, high = metrics[kind]["ci95"][method]
            assert low <= metrics[kind][method] <= high and low < high
        for pair, (difference, low, high) in metrics[kind]["differences"].items():
            first, second = pair.split("-")
            assert difference == pytest.approx(metrics[kind][first] - metrics[kind][second], abs=1e-3)
            assert low <= difference <= high
    # The drop under the shift: the same scenes before minus after, for every method.
    for method, (drop, low, high) in metrics["background_shift"]["drop"].items():
        before, after = metrics["pooled_test"][method], metrics["background_shift"][method]
        assert drop == pytest.approx(before - after, abs=1e-3) and low <= drop <= high
    # The rows are the test part's, scored by the metric: recomputed here from the prepared views and
    # the trained checkpoint, they must agree exactly.
    part = project / "data/prepared/synthetic/test_image_wise"
    records = read_index(part)
    truths = [r.grasp_list for r in records]
    images = [read_rgb(part / "images" / f"{r.key}.png") for r in records]
    masks = [read_mask(part / "masks" / f"{r.key}.png") for r in records]
    heuristic = [principal_axis_grasp(m, 25, 12) for m in masks]
    assert metrics["image_wise"]["heuristic_gt_mask"] == round(top1_accuracy(heuristic, truths).accuracy, 4)
    # Mask-GD's rows are the deployed pipeline's detections (its looks and opening check), not the bare
    # detector's: a stage that scored the bare one would differ wherever the check moves a top-1.
    stage = yaml.safe_load((project / "params.yaml").read_text())["evaluate"]
    detector = Pipeline.from_checkpoints(
        project / "models/segmenter",
        project / "models/grasp",
        turns=stage["turns"],
        opening=OpeningCheckConfig(**stage["opening_check"]),
    ).detect
    whitened = [whiten(i, m) for i, m in zip(images, masks, strict=True)]
    predicted = top1_predictions(detector, whitened, bins=19)
    assert metrics["image_wise"]["maskgd_gt_mask"] == round(top1_accuracy(predicted, truths).accuracy, 4)
    # The headline row is the deployed path's (issue 29): the registered pipeline, told to grasp the
    # central object of each test view handed to it as a frame, scores what the stage reports. A stage
    # that whitened with the whole predicted mask (its specks too) would differ where a view has several.
    deployed = Pipeline.from_registry(f"models:/{PIPELINE}@champion", project)
    frame = (0, 0, deployed.view.size)  # the view itself: cut and resized to the same pixels
    views = read_part(part)[1]
    answers = [deployed.predict(v.image, v.depth, target="central", crop=frame) for v in views]
    top = [a.best.grasp if a.best else None for a in answers]
    assert metrics["image_wise"]["maskgd"] == round(top1_accuracy(top, truths).accuracy, 4)
    # The pipeline registered for cameras without depth is the whole-image row's detector: given no
    # depth map, it scores that row.
    colours_only = Pipeline.from_registry(f"models:/{PIPELINE_RGB_ONLY}@champion", project)
    answers = [colours_only.predict(v.image, None, crop=frame) for v in views]
    assert all(len(a.objects) == 1 for a in answers)  # the view is its one object: nothing whitened
    top = [a.best.grasp if a.best else None for a in answers]
    assert metrics["image_wise"]["whole_image"] == round(top1_accuracy(top, truths).accuracy, 4)
    # The default pipeline given no depth map and asked for a colour camera's masks scores its own row.
    answers = [deployed.predict(v.image, None, target="central", crop=frame, colour_only=True) for v in views]
    top = [a.best.grasp if a.best else None for a in answers]
    assert metrics["image_wise"]["maskgd_without_depth"] == round(top1_accuracy(top, truths).accuracy, 4)
    assert metrics["image_wise"]["images"] == len(records) > 0
    multi = metrics["multi_object"]
    multi_keys = {"maskgd", "whole_image", "whole_image_on_target", "ci95", "interval_over", "targets", "scenes"}
    assert set(multi) == multi_keys | {"differences"} and multi["interval_over"] == "scenes" and multi["scenes"] == 2
    assert multi["targets"] >= 4
    # The segmenter's IoU is the segment stage's masks against the test views' own, over both tests.
    segmented, prepared = project / "data/segmented/synthetic", project / "data/prepared/synthetic"
    ious = [
        mask_iou(read_mask(segmented / test / "masks" / name), read_mask(prepared / test / "masks" / name))
        for test in ("test_image_wise", "test_object_wise")
        for name in (f"{r.key}.png" for r in read_index(prepared / test))
    ]
    assert metrics["segmentation_iou"] == round(float(np.mean(ious)), 4) and metrics["fps"] > 0
    # Taken apart by table family, the pooled test and the shifted scenes add up to the whole.
    for whole, by_family in (
        ("pooled_test", "pooled_test_by_family"),
        ("background_shift", "background_shift_by_family"),
    ):
        blocks = metrics[by_family]
        assert set(blocks) <= set(metrics["training_families"])
        assert sum(b["images"] for b in blocks.values()) == metrics[whole]["images"]
        right = sum(b["maskgd"] * b["images"] for b in blocks.values())
        # Up to rounding, well under one image.
        assert right == pytest.approx(metrics[whole]["maskgd"] * metrics[whole]["images"], abs=0.05)
    jacquard, cornell = (metrics["real_frames"][name] for name in ("jacquard", "cornell"))
    if JACQUARD_SAMPLES.exists():  # zero-shot: every real frame, each method's row, the mask's IoU
        assert jacquard["images"] == 28 and set(jacquard) >= methods | {"segmentation_iou", "ci95"}
        assert jacquard["objects"] == 6 and jacquard["interval_over"] == "objects"
    else:
        assert "skipped" in jacquard
    if CORNELL_OFFICIAL.exists():  # no true masks: no true-mask rows, no IoU; the test objects' frames only
        assert (cornell["images"], cornell["objects"], cornell["role"]) == (41, 11, "test")
        assert set(cornell) >= {"maskgd", "whole_image", "heuristic", "differences", "mask_area_fraction"}
        assert not {"maskgd_gt_mask", "heuristic_gt_mask"} & set(cornell) and cornell["segmentation_iou"] is None
        assert 0 <= cornell["mask_area_fraction"] <= 1 and cornell["frames_skipped"] == []
    else:
        assert "skipped" in cornell
    assert "Table III" in (project / "reports/evaluation.md").read_text()
    assert list((project / "reports/overlays").glob("*.png"))
    assert "evaluate.json" in dvc(project, "metrics", "show")
    lr = yaml.safe_load((project / "params.yaml").read_text())["train_grasp"]["lr"]
    set_param(project, "train_grasp.lr", lr * 2)  # one training parameter: that stage and what follows
    # Nothing upstream re-runs (but resolve_parents, which always does, in seconds); evaluate follows
    # when the retrained models differ (a dry run cannot know).
    would_run = re.findall(r"Running stage '([^']+)'", dvc(project, "repro", "--dry"))
    assert would_run == ["resolve_parents", "train_grasp", "train_grasp_whole_image"]
    set_param(project, "train_grasp.lr", lr)
    dvc(project, "plots", "show", "--out", "plots_html")

    client = use_store(project)  # the stages found the store through the repository root
    for name in (SEGMENTER, GRASP, GRASP_WHOLE_IMAGE, PIPELINE, PIPELINE_RGB_ONLY):
        assert client.get_model_version_by_alias(name, "champion").version == 1
    training = client.get_run(json.loads((project / "metrics/train_grasp_maskgd.json").read_text())["mlflow_run_id"])
    assert "val/accuracy" in training.data.metrics
    # A registered model traces back to its code, settings and exact data version.
    assert client.get_model_version(GRASP, "1").run_id == training.info.run_id
    head = run(["git", "rev-parse", "HEAD"], project).stdout.strip()
    assert training.data.tags["git_commit"] == head
    lock = yaml.safe_load((project / "dvc.lock").read_text())
    prepared_hash = next(o["md5"] for o in lock["stages"]["augment"]["outs"] if o["path"] == "data/prepared/synthetic")
    assert training.data.tags["data.data/prepared/synthetic"] == prepared_hash
    assert float(training.data.params["lr"]) == lr

    # The promoted pipeline on images it never saw: a fresh synthetic seed, and real Jacquard frames.
    generate(tmp_path / "fresh", SyntheticConfig(images=2, seed=123, tables_per_family=1))
    images = sorted((tmp_path / "fresh").rglob("pcd*r.png"))
    if JACQUARD_SAMPLES.exists():
        images += sorted(JACQUARD_SAMPLES.rglob("*_RGB.png"))[:2]
    # The default segmenter reads height above the table: each frame's depth map beside it.
    depths = [p.with_name(p.name.replace("r.png", "d.tiff").replace("_RGB.png", "_perfect_depth.tiff")) for p in images]
    # In this process (a fresh one pays 20 s of imports here); the fine-tuning test runs the console script.
    predict = ["predict", *map(str, images), "--root", str(project), "--depth", *map(str, depths)]
    assert cli([*predict, "--out", str(tmp_path / "grasps.json"), "--overlay", str(tmp_path / "overlays")]) == 0
    answers = json.loads((tmp_path / "grasps.json").read_text())["images"]
    assert [a["image"] for a in answers] == [str(p) for p in images] and not any("error" in a for a in answers)
    assert len(list((tmp_path / "overlays").glob("*_grasps.png"))) == len(images)
    # The checkpoint folder gives the same pipeline as the registered bundle.
    assert cli([*predict, "--model", str(project / "models"), "--out", str(tmp_path / "from_checkpoints.json")]) == 0
    again = json.loads((tmp_path / "from_checkpoints.json").read_text())["images"]
    assert [a["objects"] for a in again] == [a["objects"] for a in answers]

    # Fine-tuning from the registry: the segmenter from its champion. The run and the new version name
    # the parent, and a moved alias (only that) makes the stage stale.
    set_param(project, "train_segmenter.init_from", f"models:/{SEGMENTER}@champion")
    dvc(project, "repro", "train_segmenter")
    tuned = json.loads((project / "metrics/train_segmenter.json").read_text())
    assert (tuned["parent"], str(tuned["registered_version"])) == (f"models:/{SEGMENTER}/1", "2")
    assert client.get_model_version(SEGMENTER, "2").tags["parent.version"] == "1"
    assert (
        client.get_run(tuned["mlflow_run_id"]).data.tags["parent.run_id"]
        == client.get_model_version(SEGMENTER, "1").run_id
    )
    dvc(project, "repro", "resolve_parents")
    assert "up to date" in dvc(project, "status", "train_segmenter")
    promote(client, SEGMENTER, "2")
    dvc(project, "repro", "resolve_parents")
    assert re.search(r"modified:\s+models/parents/segmenter\.json", dvc(project, "status", "train_segmenter"))


def test_an_experiment_runs_and_is_compared(project):
    dvc(project, "repro", "split")
    dvc(project, "exp", "run", "split", "-S", "split.seed=5", "-n", "seed5")
    shown = dvc(project, "exp", "show", "--no-pager", "--csv")
    assert "seed5" in shown and "split.seed" in shown.splitlines()[0]


def test_data_versions_push_to_and_pull_from_a_remote(project, tmp_path):
    dvc(project, "repro", "download")
    dvc(project, "remote", "add", "-d", "local", str(tmp_path / "remote"))
    dvc(project, "push")
    shutil.rmtree(project / "data/raw/synthetic")
    shutil.rmtree(project / ".dvc/cache")
    dvc(project, "pull", "download")
    assert len(list((project / "data/raw/synthetic").rglob("pcd*r.png"))) == 10


@pytest.mark.slow  # 25-35 s of DVC and a download stage's imports; the default lane neared its 8 minutes
def test_switching_dataset_is_one_parameter(project, jacquard_root):
    params = yaml.safe_load((project / "params.yaml").read_text())
    params["dataset"] = "jacquard_samples"
    params["datasets"]["jacquard_samples"]["path"] = str(jacquard_root)
    (project / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    run([sys.executable, "-m", "dvc", "repro", "download"], project)
    manifest = json.loads((project / "data/raw/jacquard_samples.manifest.json").read_text())
    assert manifest["format"] == "jacquard" and manifest["samples"] == 28 and manifest["objects"] == 6


@pytest.mark.slow  # about 4 minutes: a tiny synthetic run, then the whole pipeline again on the frames
def test_a_users_frames_fine_tune_the_champions_into_the_promoted_pipeline(project, jacquard_root, tmp_path):
    """The README's recipe for a user's own frames, as one run: the synthetic champions, then the
    fine-tuning profile on a folder of frames (the real Jacquard samples, labelled as a user would:
    LabelMe outlines, grasp CSVs, depth beside them), then `maskgd predict` on one of them."""
    for key, value in TINY_TRAINING.items():
        set_param(project, key, value)
    jacquard = read_dataset(jacquard_root, "jacquard")
    frames = tmp_path / "my_frames"
    for index in range(len(jacquard)):
        write_frame(jacquard, index, frames, f"shot_{index:03d}")
    params = yaml.safe_load((project / "params.yaml").read_text())
    params["datasets"]["my_frames"] = {
        "format": "frames",
        "source": "path",
        "path": str(frames),
        "masks": "shipped",
        "depth_range_m": [1.2, 1.6],
        "crop": None,
    }
    (project / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    run(["git", "-c", "user.email=t@t", "-c", "user.name=t", "commit", "-qam", "tiny training, my frames"], project)
    dvc(project, "repro")  # step 1: the synthetic champions, version 1 of each

    profile = run([sys.executable, "pipelines/overrides.py", str(REPO / "profiles/finetune.yaml")], project).stdout
    tiny = [f"-S {key}={json.dumps(value, separators=(',', ':'))}" for key, value in TINY_TRAINING.items()]
    # The profile's 20 views and full-size segmenter, cut back to the tiny run's (later -S win).
    tiny += ["-S augment.copies=2", "-S train_segmenter.model.input_size=48", "-S dataset=my_frames"]
    dvc(project, "exp", "run", "-n", "my-frames", *" ".join([profile, *tiny]).split())

    assert json.loads((project / "data/raw/my_frames.manifest.json").read_text())["samples"] == len(jacquard)
    client = use_store(project)
    for name, metrics in (
        (SEGMENTER, "train_segmenter"),
        (GRASP, "train_grasp_maskgd"),
        (GRASP_WHOLE_IMAGE, "train_grasp_whole_image"),
    ):
        tuned = json.loads((project / f"metrics/{metrics}.json").read_text())
        assert (tuned["parent"], str(tuned["registered_version"])) == (f"models:/{name}/1", "2")
        assert client.get_model_version(name, "2").tags["parent.version"] == "1"
    # The profile leaves both detectors as their champions (trainable: none): no epoch, the parent kept.
    for variant in ("maskgd", "whole_image"):
        detector = json.loads((project / f"metrics/train_grasp_{variant}.json").read_text())
        assert (detector["epochs"], detector["kept_parent"]) == (0, True)
    evaluation = json.loads((project / "metrics/evaluate.json").read_text())
    assert evaluation["image_wise"]["images"] + evaluation["object_wise"]["images"] > 0
    assert "real_frames" not in evaluation  # they trained: the profile turns the zero-shot check off
    # The champions were measured on the synthetic test: they were scored on these frames' test first,
    # and the served pipeline is the better there (a tie goes to the fine-tuned one).
    promotion = json.loads((project / "reports/promotion.json").read_text())
    scored_here = promotion["champions_scored_on_this_split"]
    assert set(scored_here) == {SEGMENTER, GRASP, GRASP_WHOLE_IMAGE, PIPELINE, PIPELINE_RGB_ONLY}
    (decision,) = [d for d in promotion["decisions"] if d["name"] == PIPELINE]
    assert (decision["champion_before"], decision["champion_score_before"]) == ("1", scored_here[PIPELINE])
    assert decision["promoted"] == (decision["score"] >= scored_here[PIPELINE])
    served_version = "2" if decision["promoted"] else "1"
    assert str(client.get_model_version_by_alias(PIPELINE, "champion").version) == served_version
    listed = run([str(Path(sys.executable).parent / "maskgd"), "models", "--root", str(project)], project).stdout
    assert f"{SEGMENTER}/1" in listed and f"{GRASP}/1" in listed

    shot = frames / "shot_000.png"
    maskgd = [str(Path(sys.executable).parent / "maskgd"), "predict", str(shot), "--root", str(project)]
    run([*maskgd, "--depth", str(frames / "shot_000_depth.tiff"), "--out", str(tmp_path / "shot.json")], project)
    (answer,) = json.loads((tmp_path / "shot.json").read_text())["images"]
    assert "error" not in answer and (answer["width"], answer["height"]) == (1024, 1024)
    # Promoted, what answers is the frames run's checkpoints (not promoted, the alias stayed on version 1).
    served = Pipeline.from_registry(f"models:/{PIPELINE}@champion", project)
    for network, module, checkpoint in (
        (served.segmenter, SegmenterLitModule, "segmenter"),
        (served.detector, GraspLitModule, "grasp"),
    ):
        trained = load_trained(module, project / "models" / checkpoint).model.state_dict()
        same = all(torch.equal(value, trained[key]) for key, value in network.state_dict().items())
        assert same or not decision["promoted"]
