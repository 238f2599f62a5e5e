"""Every profile names only parameters that exist, and its configuration instantiates: a typo in a
profile would otherwise add a key that no stage reads, and `dvc exp run` would run the default."""

from __future__ import annotations

import copy

import pytest
import yaml

from maskgd.augment import AppearanceConfig, AugmentConfig
from maskgd.data.download import DatasetSource
from maskgd.evaluation import real_frame_sets
from maskgd.lineage import ParentError, names_parent, resolve_parent
from maskgd.models.detector import DetectorConfig
from maskgd.models.segmenter import SegmenterConfig
from maskgd.training.run import TrainerConfig

from conftest import REPO

PROFILES = sorted((REPO / "profiles").glob("*.yaml"))


def with_profile(params: dict, profile: dict) -> dict:
    applied = copy.deepcopy(params)
    for dotted, value in profile.items():
        *parents, key = dotted.split(".")
        node = applied
        for name in parents:
            assert isinstance(node, dict) and name in node, f"{dotted}: no {name!r} in params.yaml"
            node = node[name]
        assert key in node, f"{dotted}: params.yaml has no such key"
        node[key] = value
    return applied


@pytest.mark.parametrize("profile", PROFILES, ids=lambda path: path.name)
def test_a_profile_names_existing_parameters_and_its_configuration_instantiates(profile):
    params = with_profile(yaml.safe_load((REPO / "params.yaml").read_text()), yaml.safe_load(profile.read_text()))
    DatasetSource.from_params(params["datasets"][params["dataset"]])
    TrainerConfig(**params["trainer"]).on_this_machine()
    AugmentConfig(**params["augment"]["augmentation"])
    SegmenterConfig(**params["train_segmenter"]["model"])
    AppearanceConfig(**params["train_segmenter"]["appearance"])
    DetectorConfig(**params["train_grasp"]["model"])
    real_frame_sets(params["evaluate"]["real_frames"])
    # Every init_from is none, a well-formed registry URI, or a path.
    grasp_parents = params["train_grasp"]["init_from"]
    for init_from in (params["train_segmenter"]["init_from"], grasp_parents["maskgd"], grasp_parents["whole_image"]):
        if names_parent(init_from) and init_from.startswith("models:"):
            with pytest.raises(ParentError, match="needs the project's MLflow store"):
                resolve_parent(init_from)
