"""Shared fixtures: a small synthetic dataset and the real third-party samples in ../shared/realdata."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from maskgd.data.synthetic import SyntheticConfig, generate

REPO = Path(__file__).resolve().parents[1]
# shared/ lies beside the repository (in CI too); MASKGD_REALDATA points elsewhere.
REALDATA = Path(os.environ.get("MASKGD_REALDATA", REPO.parent / "shared" / "realdata"))
JACQUARD_SAMPLES = REALDATA / "jacquard_samples_SteveHao74_ggcnn_shahao" / "Jacquard_Samples"
CORNELL_FRAMES = REALDATA / "cornell_ivalab_grasp_annotation_tool" / "data"

SMALL_SYNTHETIC = SyntheticConfig(images=12, images_per_object=3, seed=7, backgrounds=2)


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
