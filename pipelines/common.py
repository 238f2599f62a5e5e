"""What every stage script shares: params.yaml, the repository root, JSON outputs."""

from __future__ import annotations

import json
import os
from pathlib import Path

import yaml

from maskgd.lineage import Parent, read_parent

# The repository: where the MLflow store lives. `dvc exp run --temp` runs stages in a copy and
# says where the repository is in DVC_ROOT.
ROOT = Path(os.environ.get("DVC_ROOT", Path.cwd())).resolve()

# What each training stage starts from, as the resolve_parents stage fixed it.
PARENTS = Path("models/parents")


def start_from_parent(stage: str, network) -> Parent | None:
    """Load into ``network`` the parent the resolve_parents stage fixed for ``stage``
    (``models/parents/<stage>.json``) and return it; None: the stage trains from scratch."""
    parent = read_parent(PARENTS / f"{stage}.json")
    if parent is not None:
        # torch and MLflow, only for a training that has a parent: every stage imports this module.
        from maskgd.tracking import use_store
        from maskgd.training.parents import load_parent

        load_parent(network, parent, use_store(ROOT))
    return parent


def load_params() -> dict:
    """params.yaml of the working copy the stage runs in (it differs from ROOT's in experiments)."""
    return yaml.safe_load(Path("params.yaml").read_text())


def dataset_params(params: dict) -> tuple[str, dict]:
    """The name and entry of the dataset the pipeline runs on (``dataset`` selects a ``datasets`` key)."""
    name = params["dataset"]
    try:
        return name, params["datasets"][name]
    except KeyError:
        raise SystemExit(
            f"params.yaml: dataset {name!r} is not a key of 'datasets' ({sorted(params['datasets'])})"
        ) from None


def write_json(path: str | Path, content: dict) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(content, indent=2) + "\n")
