"""Shared fixtures: a small synthetic dataset and the real third-party samples in ../shared/realdata."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
import yaml

from maskgd.data.cornell import write_rectangles
from maskgd.data.synthetic import SyntheticConfig, generate
from maskgd.grasp import Grasp, as_array, to_detection_targets

REPO = Path(__file__).resolve().parents[1]
# shared/ lies beside the repository (in CI too); MASKGD_REALDATA points elsewhere.
REALDATA = Path(os.environ.get("MASKGD_REALDATA", REPO.parent / "shared" / "realdata"))
JACQUARD_SAMPLES = REALDATA / "jacquard_samples_SteveHao74_ggcnn_shahao" / "Jacquard_Samples"
CORNELL_FRAMES = REALDATA / "cornell_ivalab_grasp_annotation_tool" / "data"
# The official Cornell frames pcd0100-pcd0160, without z.txt: data/real_frames groups them by object.
CORNELL_OFFICIAL = REALDATA / "cornell_01_XiongCaiyu_Tensorrt-robotic-grasping"

SMALL_SYNTHETIC = SyntheticConfig(images=12, images_per_object=3, seed=7, tables_per_family=2)


def require(path: Path) -> Path:
    if not path.exists():
        pytest.skip(f"real data not found at {path} (it ships in shared/realdata beside the repository)")
    return path


@pytest.fixture(scope="session")
def synthetic_root(tmp_path_factory) -> Path:
    """A small synthetic dataset; tests must not modify it (copy it first)."""
    root = tmp_path_factory.mktemp("synthetic") / "raw"
    generate(root, SMALL_SYNTHETIC)
    return root


@pytest.fixture(scope="session")
def jacquard_root() -> Path:
    return require(JACQUARD_SAMPLES)


@pytest.fixture(scope="session")
def cornell_frames() -> Path:
    return require(CORNELL_FRAMES)


@pytest.fixture(scope="session")
def cornell_official() -> Path:
    return require(CORNELL_OFFICIAL)


@pytest.fixture(scope="session")
def prepared_root(synthetic_root, tmp_path_factory) -> Path:
    """Training-ready train and val parts of the small synthetic set, as 64x64 views, with the
    generator's true masks (the labelling stage is tested on its own)."""
    from maskgd.augment import AugmentConfig, ViewConfig
    from maskgd.data import read_cornell
    from maskgd.data.prepared import MaskChoice, prepare_part

    root = tmp_path_factory.mktemp("prepared")
    dataset = read_cornell(synthetic_root)
    view = ViewConfig(crop=320, size=64)
    prepare_part(
        dataset,
        dataset.sample_ids[:9],
        root / "train",
        view,
        MaskChoice(None, {}),
        copies=2,
        augment_config=AugmentConfig(),
        seed=0,
    )
    prepare_part(dataset, dataset.sample_ids[9:], root / "val", view, MaskChoice(None, {}))
    return root


@pytest.fixture
def mlflow_root(tmp_path, monkeypatch) -> Path:
    """A project root with its own, empty MLflow store."""
    monkeypatch.setenv("MLFLOW_DISABLE_TELEMETRY", "true")
    return tmp_path


# A copy of the project as users run it, for tests of the DVC pipeline and its stage scripts.


def run(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    env = os.environ | {
        "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}",
        "DVC_NO_ANALYTICS": "1",
        "MLFLOW_DISABLE_TELEMETRY": "true",
    }
    result = subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True)
    assert result.returncode == 0, f"{' '.join(args)} failed:\n{result.stdout}\n{result.stderr}"
    return result


def make_project(copy: Path, workers: int = 1) -> Path:
    """A git + DVC copy of the repository's tracked files at ``copy``, with tiny parameters (the
    training tests' views) and ``workers`` processes in each data stage."""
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
    synthetic = dict(images=10, images_per_object=2, tables_per_family=2, workers=workers)
    params["datasets"]["synthetic"]["synthetic"].update(synthetic)
    # The copy lies elsewhere: the real frames by their absolute path (absent, the set is skipped).
    real = {"jacquard": JACQUARD_SAMPLES, "cornell": CORNELL_OFFICIAL}
    for frames in params["evaluate"]["real_frames"]:
        frames["path"] = str(real[frames["name"]])
    params["mask_label"]["workers"] = params["augment"]["workers"] = workers
    params["augment"]["copies"] = 2
    params["augment"]["size"] = TINY_TRAINING["augment.size"]
    params["split"]["multi_object_scenes"] = 2
    (copy / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    run(["git", "init", "-q"], copy)
    run(["git", "add", "-A"], copy)
    run(["git", "-c", "user.email=t@t", "-c", "user.name=t", "commit", "-qm", "copy"], copy)
    return copy


@pytest.fixture(scope="session")
def data_project(tmp_path_factory) -> Path:
    """The tiny project with its data stages run (`dvc repro augment`), once per test run: tests read
    it as it is and change only copies of it (``project``), since a build costs a minute or more."""
    project = make_project(tmp_path_factory.mktemp("data_project") / "project")
    dvc(project, "repro", "augment")
    return project


@pytest.fixture
def project(data_project, tmp_path) -> Path:
    """A copy of ``data_project`` to change: its git history, dvc.lock and DVC cache come along, so
    only what a test changes runs again."""
    return Path(shutil.copytree(data_project, tmp_path / "project", symlinks=True))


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
    # On (the default has it off), so the stage's Mask-GD rows are seen to go through the deployed check.
    "evaluate.opening_check.weight": 0.2,
}


def outer_contours(mask: np.ndarray) -> tuple[np.ndarray, ...]:
    return cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)[0]


def write_frame(dataset, index: int, folder: Path, name: str, corners: bool = False, depth: bool = True) -> None:
    """One Jacquard sample as a user's frame: the image, its outline drawn as a LabelMe polygon
    labelled with the object, the grasps as CSV (or Cornell corners), the depth map."""
    sample = dataset[index]
    folder.mkdir(parents=True, exist_ok=True)
    shutil.copy(sample.path, folder / f"{name}.png")
    shapes = [
        {"label": sample.object_id, "shape_type": "polygon", "points": c[:, 0].tolist()}
        for c in outer_contours(sample.mask)
        if len(c) >= 3
    ]
    height, width = sample.mask.shape
    drawing = {"shapes": shapes, "imageHeight": height, "imageWidth": width, "imagePath": f"{name}.png"}
    (folder / f"{name}.json").write_text(json.dumps(drawing))
    if corners:
        write_rectangles(folder / f"{name}cpos.txt", sample.grasps)
    else:
        rows = "".join(f"{g.x},{g.y},{g.theta},{g.w},{g.h}\n" for g in sample.grasps)
        (folder / f"{name}_grasps.csv").write_text("x,y,theta,w,h\n" + rows)
    if depth:
        shutil.copy(dataset.entries[index].depth_path, folder / f"{name}_depth.tiff")


def detection(grasps: list[Grasp], scores: list[float]) -> dict[str, torch.Tensor]:
    """A detector's answer for one image (``boxes``, ``labels``, ``scores``) that decodes to ``grasps``."""
    labels, boxes = to_detection_targets(as_array(grasps))
    return {
        "boxes": torch.tensor(boxes, dtype=torch.float32).reshape(-1, 4),
        "labels": torch.tensor(labels, dtype=torch.int64),
        "scores": torch.tensor(scores, dtype=torch.float32),
    }
