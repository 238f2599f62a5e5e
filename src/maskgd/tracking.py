"""MLflow: the project's store, run provenance, and the model registry.

The store is SQLite (tracking and registry) at ``<root>/mlruns/mlflow.db`` with artifacts under
``<root>/mlruns/artifacts``, always addressed by absolute paths built from the repository root, so
runs from ``dvc exp run --temp`` (which work in a copy) land in the same store.
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import mlflow
import yaml
from mlflow import MlflowClient
from mlflow.entities.model_registry import ModelVersion

SEGMENTER = "maskgd-segmenter"
GRASP = "maskgd-grasp"
GRASP_WHOLE_IMAGE = "maskgd-grasp-whole-image"
PIPELINE = "maskgd"
PIPELINE_RGB_ONLY = "maskgd-rgb-only"  # for cameras without depth: the whole-image detector as a pipeline

os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")


def tracking_uri(root: Path) -> str:
    return f"sqlite:///{(Path(root) / 'mlruns' / 'mlflow.db').resolve()}"


def artifact_location(root: Path, experiment: str) -> str:
    return (Path(root) / "mlruns" / "artifacts" / experiment).resolve().as_uri()


def use_store(root: Path) -> MlflowClient:
    """Point MLflow (this process) at the project's store and return a client for it."""
    (Path(root) / "mlruns").mkdir(parents=True, exist_ok=True)
    uri = tracking_uri(root)
    mlflow.set_tracking_uri(uri)
    mlflow.set_registry_uri(uri)
    return MlflowClient(uri, uri)


def experiment_id(root: Path, name: str) -> str:
    client = use_store(root)
    experiment = client.get_experiment_by_name(name)
    if experiment is not None:
        return experiment.experiment_id
    return client.create_experiment(name, artifact_location=artifact_location(root, name))


# Tracked files that the stages themselves rewrite: a change there is a result, not different code.
STAGE_WRITTEN = ("metrics", "plots", "reports", "dvc.lock", "models/parents")


def git_commit(root: Path) -> str:
    """The commit the code ran at, with ``-dirty`` when tracked files (other than the stages' own
    outputs) differ from it."""

    def git(*args: str) -> str:
        result = subprocess.run(["git", *args], cwd=root, capture_output=True, text=True)
        return result.stdout.strip() if result.returncode == 0 else ""

    commit = git("rev-parse", "HEAD") or "unknown"
    changed = git(
        "status", "--porcelain", "--untracked-files=no", "--", ".", *(f":(exclude){p}" for p in STAGE_WRITTEN)
    )
    return commit + ("-dirty" if changed else "")


def data_hashes(root: Path, paths: list[str]) -> dict[str, str]:
    """DVC's hashes of data folders, read from ``dvc.lock`` (where the stages that wrote them left
    them), so that a run names the exact data version it used."""
    lock = Path(root) / "dvc.lock"
    if not lock.exists():
        return {}
    outs = {
        out["path"]: out.get("md5") or out.get("hash", "")
        for stage in (yaml.safe_load(lock.read_text()) or {}).get("stages", {}).values()
        for out in stage.get("outs", [])
    }
    return {f"data.{path}": outs[path] for path in paths if path in outs}


def provenance_tags(root: Path, data_paths: list[str]) -> dict[str, str]:
    return {"git_commit": git_commit(root), **data_hashes(root, data_paths)}


# What a registered network needs beside the project's own classes (which the project's environment
# provides). Stated, not inferred: MLflow's inference loads the model in a subprocess (seconds per
# training stage) and, for a detector, left torchvision out.
TORCH_MODEL_REQUIREMENTS = ["torch", "torchvision", "numpy"]


def register_pytorch_model(
    root: Path, run_id: str, model, name: str, tags: dict[str, str] | None = None
) -> ModelVersion:
    """Log ``model`` to the run and register it as a new version of ``name``, with ``tags`` on the
    version (its parent's, for a fine-tuned model).

    Pickle serialisation: MLflow's default (pt2 export) needs an input example and cannot handle a
    detector's list-of-dicts output.
    """
    client = use_store(root)
    with mlflow.start_run(run_id=run_id):
        info = mlflow.pytorch.log_model(
            model,
            name="model",
            serialization_format="pickle",
            pip_requirements=TORCH_MODEL_REQUIREMENTS,
            registered_model_name=name,
        )
    for key, value in (tags or {}).items():
        client.set_model_version_tag(name, info.registered_model_version, key, value)
    return client.get_model_version(name, info.registered_model_version)
