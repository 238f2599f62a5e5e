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
