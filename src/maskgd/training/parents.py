"""A training's parent (:class:`maskgd.lineage.Parent`) loaded: its network's weights, from the
registry or from a checkpoint, into the new network where every tensor fits."""

from __future__ import annotations

import hashlib
import io
from pathlib import Path

import mlflow.pytorch
import torch
from mlflow import MlflowClient
from mlflow.exceptions import MlflowException
from torch import nn

from maskgd.lineage import Parent, ParentError
from maskgd.models.weights import apply_weights


def parent_state(parent: Parent, client: MlflowClient | None = None) -> dict[str, torch.Tensor]:
    """The parent's network weights (the state dict of the module the LightningModule calls
    ``model``, which is what the registry holds); ``client``: the project's store, for a registered
    parent."""
    if parent.model is not None:
        if client is None:
            raise ParentError(f"{parent.uri}: a registered parent needs the project's MLflow store")
        try:
            location = client.get_model_version_download_uri(parent.model, parent.version)
            return mlflow.pytorch.load_model(location, map_location="cpu").state_dict()
        except MlflowException as error:
            raise ParentError(f"{parent.uri}: cannot load the registered model ({error.message})") from error
    path = Path(parent.uri)
    content = path.read_bytes()  # read once: hashed, then loaded
    if hashlib.sha256(content).hexdigest() != parent.sha256:
        raise ParentError(f"{path}: changed since init_from was resolved; resolve it again")
    try:
        state = torch.load(io.BytesIO(content), map_location="cpu", weights_only=False)["state_dict"]
    except Exception as error:  # truncated, not a Lightning checkpoint
        raise ParentError(f"{path}: not a readable Lightning checkpoint ({error})") from error
    return {k.removeprefix("model."): v for k, v in state.items() if k.startswith("model.")}


def load_parent(network: nn.Module, parent: Parent, client: MlflowClient | None = None) -> None:
    """Start ``network`` from ``parent``'s weights; a parent of another architecture is refused with
    the tensors that differ (:func:`maskgd.models.weights.apply_weights`)."""
    apply_weights(network, parent_state(parent, client), parent.uri, name="parent")
