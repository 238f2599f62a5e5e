"""Promotion in the MLflow model registry, by aliases (MLflow's stages are deprecated).

Every evaluated version gets the alias ``challenger`` and tags with its test accuracy and the split
it was measured on. It takes ``champion`` only when its accuracy on that same split is at least the
current champion's (the first version simply becomes champion); a champion measured on another split
is compared by its score on this one where the caller measured it
(:mod:`maskgd.evaluation.champions`), and replaced only where nobody could. A person can move ``champion`` by
hand with :func:`promote`. Aliases are per model, so two promotions at once leave each alias on
exactly one version; the later write wins.
"""

from __future__ import annotations

import random
import time
from collections.abc import Callable
from dataclasses import dataclass

from mlflow import MlflowClient
from mlflow.exceptions import MlflowException

from maskgd.tracking import GRASP, GRASP_WHOLE_IMAGE, PIPELINE, PIPELINE_RGB_ONLY

CHAMPION, CHALLENGER = "champion", "challenger"
SCORE_TAG, SPLIT_TAG = "test_score", "test_split"
# A champion's score on a split other than its own, where a later evaluation measured it: ``test_score:<split>``.
SCORE_ON_TAG = f"{SCORE_TAG}:"
# The row of the evaluation's tests each registered model is scored by; the segmenter: its mask IoU.
EVALUATED_ROW = {
    GRASP: "maskgd",
    GRASP_WHOLE_IMAGE: "whole_image",
    PIPELINE: "maskgd",
    PIPELINE_RGB_ONLY: "whole_image",
}


class RegistryError(LookupError):
    """A model or version that is not in the registry."""


@dataclass(frozen=True)
class Decision:
    name: str
    version: str
    score: float
    champion_before: str | None
    champion_score_before: float | None
    promoted: bool


def _version(client: MlflowClient, name: str, version: str):
    try:
        return client.get_model_version(name, str(version))
    except MlflowException as error:
        raise RegistryError(f"model {name!r} has no version {version}") from error


def _write(call: Callable[[], object], attempts: int = 8) -> None:
    """One registry write, retried where concurrent writers collide: MLflow's SQL store moves an alias
    by a read then a write, so two processes moving it at once can collide on its unique key, and
    SQLite refuses a write while another holds the lock. The loser waits and writes again."""
    for attempt in range(attempts):
        try:
            call()
            return
        except MlflowException as error:
            collided = any(sign in str(error) for sign in ("UNIQUE constraint", "IntegrityError", "database is locked"))
            if not collided or attempt == attempts - 1:
                raise
            time.sleep(0.05 * (attempt + 1) * (1 + random.random()))


def _set_alias(client: MlflowClient, name: str, alias: str, version: str) -> None:
    _write(lambda: client.set_registered_model_alias(name, alias, str(version)))


def champion(client: MlflowClient, name: str):
    """The champion version of ``name``, or None."""
    try:
        return client.get_model_version_by_alias(name, CHAMPION)
    except MlflowException:
        return None


def record_and_promote(
    client: MlflowClient,
    name: str,
    version: str,
    score: float,
    split: str,
    extra_tags: dict[str, str] | None = None,
    champion_score: float | None = None,
) -> Decision:
    """Tag ``version`` with its score on ``split``, make it the challenger, and the champion when it
    is at least as good as the champion on the same split. A champion measured on another split is
    compared by ``champion_score``, its score on ``split`` measured by the caller (kept on the champion
    as a :data:`SCORE_ON_TAG` tag); without one it is replaced (the scores cannot be compared)."""
    _version(client, name, version)
    for key, value in {SCORE_TAG: f"{score:.6f}", SPLIT_TAG: split, **(extra_tags or {})}.items():
        _write(lambda key=key, value=value: client.set_model_version_tag(name, str(version), key, value))
    _set_alias(client, name, CHALLENGER, version)
    current = champion(client, name)
    current_score = None
    if current is not None and current.tags.get(SPLIT_TAG) == split and SCORE_TAG in current.tags:
        current_score = float(current.tags[SCORE_TAG])
    elif current is not None:
        current_score = champion_score
        if champion_score is not None:
            key, value = f"{SCORE_ON_TAG}{split}", f"{champion_score:.6f}"
            _write(lambda: client.set_model_version_tag(name, str(current.version), key, value))
    promoted = (
        current is None or current_score is None or score >= current_score or str(current.version) == str(version)
    )
    if promoted:
        _set_alias(client, name, CHAMPION, version)
    return Decision(name, str(version), score, str(current.version) if current else None, current_score, promoted)


def promote_evaluated(
    client: MlflowClient,
    versions: dict[str, str],
    metrics: dict,
    tests: list[str],
    split: str,
    champion_scores: dict[str, float] | None = None,
) -> list[Decision]:
    """:func:`record_and_promote` each evaluated version (``versions``: model name -> version) by its
    score on the primary test, the first of ``tests``, in the evaluate stage's ``metrics``: a detector
    or the pipeline by its row's accuracy (every test's in a tag), the segmenter by its mask IoU;
    ``champion_scores``: the same figures of champions measured on other splits (:func:`measured_elsewhere`)."""
    decisions = []
    for name, version in versions.items():
        row = EVALUATED_ROW.get(name)
        score = metrics["segmentation_iou"] if row is None else metrics[tests[0]][row]
        extra = {} if row is None else {f"accuracy_{test}": str(metrics[test][row]) for test in tests}
        earlier = (champion_scores or {}).get(name)
        decisions.append(record_and_promote(client, name, version, score, _scored_on(split, tests[0]), extra, earlier))
    return decisions


def _scored_on(split: str, primary_test: str) -> str:
    """The split tag of a version :func:`promote_evaluated` scored on ``split``'s ``primary_test``."""
    return f"{split}:{primary_test}"


def measured_elsewhere(client: MlflowClient, names: list[str], split: str, primary_test: str) -> list[str]:
    """Those of ``names`` whose champion was measured on a split other than ``split``'s ``primary_test``
    (the split :func:`promote_evaluated` records): the champions to score on it before promoting."""
    here = _scored_on(split, primary_test)
    elsewhere = []
    for name in names:
        current = champion(client, name)
        if current is not None and current.tags.get(SPLIT_TAG) != here:
            elsewhere.append(name)
    return elsewhere


def promote(client: MlflowClient, name: str, version: str) -> None:
    """Move ``champion`` to ``version`` by hand; a version that does not exist is refused."""
    _version(client, name, version)
    _set_alias(client, name, CHAMPION, version)


def describe(client: MlflowClient) -> list[dict]:
    """Every registered model and version with its aliases, score, split, parent (the version or
    checkpoint it was fine-tuned from) and its scores on other splits as a champion (split -> score),
    newest first."""
    rows = []
    for model in client.search_registered_models():
        # Search results leave aliases out: each version is read again in full.
        found = sorted(client.search_model_versions(f"name='{model.name}'"), key=lambda v: -int(v.version))
        for version in (client.get_model_version(model.name, v.version) for v in found):
            rows.append(
                {
                    "name": model.name,
                    "version": str(version.version),
                    "aliases": sorted(version.aliases),
                    "score": version.tags.get(SCORE_TAG),
                    "split": version.tags.get(SPLIT_TAG),
                    "run_id": version.run_id,
                    "parent": version.tags.get("parent.uri"),
                    "scores_elsewhere": {
                        key.removeprefix(SCORE_ON_TAG): value
                        for key, value in sorted(version.tags.items())
                        if key.startswith(SCORE_ON_TAG)
                    },
                }
            )
    return rows
