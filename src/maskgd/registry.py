"""Promotion in the MLflow model registry, by aliases (MLflow's stages are deprecated).

Every evaluated version gets the alias ``challenger`` and tags with its test accuracy and the split
it was measured on. It takes ``champion`` only when its accuracy on that same split is at least the
current champion's (the first version simply becomes champion). A person can move ``champion`` by
hand with :func:`promote`. Aliases are per model, so two promotions at once leave each alias on
exactly one version; the later write wins.
"""

from __future__ import annotations

from dataclasses import dataclass

from mlflow import MlflowClient
from mlflow.exceptions import MlflowException

CHAMPION, CHALLENGER = "champion", "challenger"
SCORE_TAG, SPLIT_TAG = "test_score", "test_split"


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


def champion(client: MlflowClient, name: str):
    """The champion version of ``name``, or None."""
    try:
        return client.get_model_version_by_alias(name, CHAMPION)
    except MlflowException:
        return None


def record_and_promote(
    client: MlflowClient, name: str, version: str, score: float, split: str, extra_tags: dict[str, str] | None = None
) -> Decision:
    """Tag ``version`` with its score on ``split``, make it the challenger, and the champion when it
    is at least as good as the champion on the same split (a champion measured on another split is
    replaced: the scores cannot be compared)."""
    _version(client, name, version)
    for key, value in {SCORE_TAG: f"{score:.6f}", SPLIT_TAG: split, **(extra_tags or {})}.items():
        client.set_model_version_tag(name, str(version), key, value)
    client.set_registered_model_alias(name, CHALLENGER, str(version))
    current = champion(client, name)
    current_score = None
    if current is not None and current.tags.get(SPLIT_TAG) == split and SCORE_TAG in current.tags:
        current_score = float(current.tags[SCORE_TAG])
    promoted = (
        current is None or current_score is None or score >= current_score or str(current.version) == str(version)
    )
    if promoted:
        client.set_registered_model_alias(name, CHAMPION, str(version))
    return Decision(name, str(version), score, str(current.version) if current else None, current_score, promoted)


def promote(client: MlflowClient, name: str, version: str) -> None:
    """Move ``champion`` to ``version`` by hand; a version that does not exist is refused."""
    _version(client, name, version)
    client.set_registered_model_alias(name, CHAMPION, str(version))


def describe(client: MlflowClient) -> list[dict]:
    """Every registered model and version with its aliases, score and split, newest first."""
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
                }
            )
    return rows
