"""The DVC pipeline as users run it: `dvc repro` in a copy of the repository, on tiny parameters."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from maskgd.tracking import GRASP, GRASP_WHOLE_IMAGE, SEGMENTER, use_store

from conftest import REPO


def run(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    env = os.environ | {
        "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}",
        "DVC_NO_ANALYTICS": "1",
        "MLFLOW_DISABLE_TELEMETRY": "true",
    }
    result = subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True)
    assert result.returncode == 0, f"{' '.join(args)} failed:\n{result.stdout}\n{result.stderr}"
    return result


@pytest.fixture
def project(tmp_path) -> Path:
    """A git + DVC copy of the repository's tracked files, with tiny parameters."""
    copy = tmp_path / "project"
    tracked = subprocess.run(
        ["git", "ls-files", "--cached", "--others", "--exclude-standard"],
        cwd=REPO,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    for name in tracked:
        if (REPO / name).is_file() and not name.startswith("data/raw/"):
            (copy / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(REPO / name, copy / name)
    (copy / "dvc.lock").unlink(missing_ok=True)
    params = yaml.safe_load((copy / "params.yaml").read_text())
    params["datasets"]["synthetic"]["synthetic"].update(images=10, images_per_object=2, backgrounds=2, workers=1)
    params["mask_label"]["workers"] = params["augment"]["workers"] = 1
    params["augment"]["copies"] = 2
    (copy / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    run(["git", "init", "-q"], copy)
    run(["git", "add", "-A"], copy)
    run(["git", "-c", "user.email=t@t", "-c", "user.name=t", "commit", "-qm", "copy"], copy)
    return copy


def dvc(project: Path, *args: str) -> str:
    return run([sys.executable, "-m", "dvc", *args], project).stdout


def set_param(project: Path, dotted: str, value) -> None:
    params = yaml.safe_load((project / "params.yaml").read_text())
    *parents, key = dotted.split(".")
    node = params
    for parent in parents:
        node = node[parent]
    node[key] = value
    (project / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))


def test_repro_builds_every_data_stage_and_reruns_only_what_changed(project):
    dvc(project, "repro", "augment")
    manifest = json.loads((project / "data/raw/synthetic.manifest.json").read_text())
    assert manifest["samples"] == 10 and manifest["objects"] == 5
    quality = json.loads((project / "metrics/mask_label.json").read_text())
    assert quality["measured"] == 10 and quality["mean_iou"] >= 0.9
    split = json.loads((project / "data/splits/synthetic/split.json").read_text())
    assert split["protocol"] == "joint" and split["test"]["object_wise"] and split["train"]
    shifted = sorted(p.name for p in (project / "data/splits/synthetic/background_shift").rglob("pcd*r.png"))
    assert shifted == sorted(f"pcd{int(i):04d}r.png" for ids in split["test"].values() for i in ids)
    train = json.loads((project / "data/prepared/synthetic/train/index.json").read_text())
    assert len(train) == 2 * len(split["train"])

    assert "didn't change" in dvc(project, "repro", "augment")
    assert not any("Running stage" in line for line in dvc(project, "repro", "augment").splitlines())
    set_param(project, "augment.copies", 3)
    rerun = dvc(project, "repro", "augment")
    assert "Running stage 'augment'" in rerun and "Running stage 'split'" not in rerun
    assert len(json.loads((project / "data/prepared/synthetic/train/index.json").read_text())) == 3 * len(
        split["train"]
    )


TINY_TRAINING = {
    "augment.size": 64,
    "train_segmenter.model.width": 0.125,
    "train_segmenter.model.decoder_channels": [8, 8, 16, 16],
    "train_segmenter.model.input_size": 48,
    "train_segmenter.max_epochs": 1,
    "train_segmenter.batch_size": 4,
    "train_grasp.model.image_size": 64,
    "train_grasp.model.anchor_sizes": [8, 16, 32],
    "train_grasp.model.rpn_post_nms_top_n_train": 100,
    "train_grasp.model.sampled_rois": 16,
    "train_grasp.max_epochs": 1,
    "train_grasp.val_check_interval": 1.0,
    "train_grasp.batch_size": 2,
    "evaluate.latency_images": 3,
    "evaluate.overlays": 1,
}


def test_repro_trains_evaluates_tracks_and_promotes(project):
    for key, value in TINY_TRAINING.items():
        set_param(project, key, value)
    dvc(project, "repro", "evaluate")
    metrics = json.loads((project / "metrics/evaluate.json").read_text())
    for kind in ("image_wise", "object_wise"):
        assert set(metrics[kind]) == {"maskgd", "maskgd_gt_mask", "whole_image", "images"}
        assert all(0 <= metrics[kind][key] <= 1 for key in ("maskgd", "maskgd_gt_mask", "whole_image"))
    assert set(metrics["background_shift"]) == {"maskgd", "whole_image", "images"}
    assert 0 <= metrics["segmentation_iou"] <= 1 and metrics["fps"] > 0
    assert "Table III" in (project / "reports/evaluation.md").read_text()
    assert list((project / "reports/overlays").glob("*.png"))
    assert "evaluate.json" in dvc(project, "metrics", "show")
    dvc(project, "plots", "show", "--out", "plots_html")

    client = use_store(project)  # the stages found the store through the repository root
    for name in (SEGMENTER, GRASP, GRASP_WHOLE_IMAGE):
        assert client.get_model_version_by_alias(name, "champion").version == 1
    run = client.get_run(json.loads((project / "metrics/train_grasp_maskgd.json").read_text())["mlflow_run_id"])
    assert run.data.tags["data.data/prepared/synthetic"] and run.data.tags["git_commit"]
    assert "val/accuracy" in run.data.metrics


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


def test_switching_dataset_is_one_parameter(project, jacquard_root):
    params = yaml.safe_load((project / "params.yaml").read_text())
    params["dataset"] = "jacquard_samples"
    params["datasets"]["jacquard_samples"]["path"] = str(jacquard_root)
    (project / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    run([sys.executable, "-m", "dvc", "repro", "download"], project)
    manifest = json.loads((project / "data/raw/jacquard_samples.manifest.json").read_text())
    assert manifest["format"] == "jacquard" and manifest["samples"] == 28 and manifest["objects"] == 6
