"""Where a training run starts from: ``init_from``, resolved to a fixed parent, and its lineage.

``init_from`` is ``none``, a registry URI (``models:/maskgd-segmenter@champion``,
``models:/maskgd-grasp/3``) or a Lightning checkpoint (a ``.ckpt`` file, or a stage's folder holding
``best.ckpt``). :func:`resolve_parent` turns it into a :class:`Parent` that no longer moves: an alias
becomes the version it points to now, a checkpoint its SHA-256. Written to a file that the training
stage depends on, it makes DVC re-run the training when the alias moves or the file changes, and
nothing else. The parent's network is loaded into the new one (only where every tensor fits) by
:mod:`maskgd.training.parents`.
"""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Protocol

_REGISTRY_URI = re.compile(r"^models:/(?P<name>[^/@]+)(?:@(?P<alias>[^/@]+)|/(?P<version>\d+))$")


class RegistryClient(Protocol):
    """What resolving a registry URI asks of the project's :class:`mlflow.MlflowClient`. Named here, not
    imported: the resolve_parents stage runs on every `dvc repro` and takes 0.3 s without MLflow, seconds
    with it; the weights, which need torch and MLflow, load in :mod:`maskgd.training.parents`."""

    def get_model_version_by_alias(self, name: str, alias: str): ...

    def get_model_version(self, name: str, version: str): ...


class ParentError(LookupError):
    """An ``init_from`` that cannot be resolved or read; the message names it."""


@dataclass(frozen=True)
class Parent:
    """A resolved ``init_from``: ``uri`` is fixed (``models:/NAME/VERSION`` or a checkpoint path)."""

    init_from: str
    uri: str
    model: str | None = None
    version: str | None = None
    run_id: str | None = None
    sha256: str | None = None

    def tags(self) -> dict[str, str]:
        """The MLflow tags a run (and a registered version) started from this parent carries."""
        return {f"parent.{k}": v for k, v in asdict(self).items() if v}

    def to_dict(self) -> dict:
        return asdict(self)


def read_parent(path: Path) -> Parent | None:
    """The parent a ``resolve_parents`` file records (None: from scratch)."""
    path = Path(path)
    try:
        recorded = json.loads(path.read_text())["parent"]
    except (OSError, ValueError, KeyError) as error:
        raise ParentError(f"{path}: not a resolved parent ({error}); run the resolve_parents stage") from error
    return Parent(**recorded) if recorded else None


def names_parent(init_from: str | None) -> bool:
    return init_from not in (None, "", "none")


def resolve_parent(init_from: str | None, client: RegistryClient | None = None) -> Parent | None:
    """The fixed parent ``init_from`` names now (None for ``none``); ``client``: the project's store,
    needed for registry URIs."""
    if not names_parent(init_from):
        return None
    match = _REGISTRY_URI.match(init_from)
    if match:
        if client is None:
            raise ParentError(f"init_from {init_from!r}: a registry URI needs the project's MLflow store")
        from mlflow.exceptions import MlflowException  # only for a registry URI (see RegistryClient)

        name, alias, version = match["name"], match["alias"], match["version"]
        try:
            found = client.get_model_version_by_alias(name, alias) if alias else client.get_model_version(name, version)
        except MlflowException as error:
            raise ParentError(f"init_from {init_from!r}: not in the registry ({error.message})") from error
        return Parent(init_from, f"models:/{name}/{found.version}", name, str(found.version), found.run_id)
    if init_from.startswith("models:"):
        raise ParentError(f"init_from {init_from!r}: registry URIs read models:/NAME@ALIAS or models:/NAME/VERSION")
    path = _checkpoint_file(Path(init_from).expanduser())
    return Parent(init_from, str(path.resolve()), sha256=hashlib.sha256(path.read_bytes()).hexdigest())


def _checkpoint_file(path: Path) -> Path:
    if path.is_dir():
        path = path / "best.ckpt"
    if not path.is_file():
        raise ParentError(f"init_from {str(path)!r}: no checkpoint there (a .ckpt file or a folder with best.ckpt)")
    return path
