"""Seeded, published train / validation / test splits: image-wise, object-wise, or both at once.

Protocols (``protocol``):

* ``image_wise``: images are dealt into ``folds`` folds at random; fold ``fold`` is the test set.
* ``object_wise``: whole objects are dealt into folds, so no object is on both sides.
* ``joint`` (the default): one model serves both measures. Fold ``fold`` of the *objects* is the
  object-wise test set; of the remaining images, fold ``fold`` is the image-wise test set (unseen
  images of objects seen in training); the rest trains. The paper trains one model per split
  instead; that is ``image_wise`` and ``object_wise`` run one after the other.

Validation is carved out of the training part (by object for ``object_wise``, by image otherwise).
Everything is decided by ``seed``, and the result is written as plain lists of sample ids.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

PROTOCOLS = ("joint", "image_wise", "object_wise")


@dataclass
class Split:
    protocol: str
    seed: int
    folds: int
    fold: int
    train: list[str]
    val: list[str]
    test: dict[str, list[str]] = field(default_factory=dict)

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=2) + "\n"

    @classmethod
    def read(cls, path: Path) -> Split:
        return cls(**json.loads(Path(path).read_text()))

    @property
    def parts(self) -> dict[str, list[str]]:
        """Every part by name: ``train``, ``val`` and ``test_<kind>``."""
        return {"train": self.train, "val": self.val} | {f"test_{kind}": ids for kind, ids in self.test.items()}


def _deal(keys: Sequence[str], folds: int, rng: np.random.Generator) -> list[list[str]]:
    """``keys`` shuffled and dealt into ``folds`` folds of nearly equal size."""
    order = [keys[i] for i in rng.permutation(len(keys))]
    return [sorted(order[i::folds]) for i in range(folds)]


def _carve(ids: list[str], groups: dict[str, str] | None, fraction: float, rng: np.random.Generator):
    """Split ``ids`` into (kept, carved) with about ``fraction`` carved, whole groups at a time."""
    if fraction <= 0:
        return sorted(ids), []
    keys = sorted({groups[i] for i in ids}) if groups else sorted(ids)
    count = max(1, round(len(keys) * fraction)) if len(keys) > 1 else 0
    chosen = {keys[i] for i in rng.permutation(len(keys))[:count]}
    carved = [i for i in ids if (groups[i] if groups else i) in chosen]
    return sorted(set(ids) - set(carved)), sorted(carved)


def make_split(
    sample_ids: Sequence[str],
    object_ids: Sequence[str],
    protocol: str = "joint",
    folds: int = 5,
    fold: int = 0,
    val_fraction: float = 0.1,
    seed: int = 0,
) -> Split:
    """Split samples; ``object_ids[i]`` is the object shown in ``sample_ids[i]``."""
    if protocol not in PROTOCOLS:
        raise ValueError(f"protocol must be one of {PROTOCOLS}, got {protocol!r}")
    if not 2 <= folds or not 0 <= fold < folds:
        raise ValueError(f"need folds >= 2 and 0 <= fold < folds, got folds={folds}, fold={fold}")
    if len(sample_ids) != len(object_ids) or len(set(sample_ids)) != len(sample_ids):
        raise ValueError("sample ids must be unique and have one object id each")
    rng = np.random.default_rng(seed)
    object_of = dict(zip(sample_ids, object_ids, strict=True))
    ids = sorted(sample_ids)
    test: dict[str, list[str]] = {}
    if protocol in ("joint", "object_wise"):
        objects = sorted(set(object_ids))
        if len(objects) < folds:
            raise ValueError(f"{len(objects)} objects cannot fill {folds} object-wise folds")
        held_out = set(_deal(objects, folds, rng)[fold])
        test["object_wise"] = [i for i in ids if object_of[i] in held_out]
        ids = [i for i in ids if object_of[i] not in held_out]
    if protocol in ("joint", "image_wise"):
        test["image_wise"] = _deal(ids, folds, rng)[fold]
        ids = sorted(set(ids) - set(test["image_wise"]))
    train, val = _carve(ids, object_of if protocol == "object_wise" else None, val_fraction, rng)
    return Split(protocol=protocol, seed=seed, folds=folds, fold=fold, train=train, val=val, test=test)
