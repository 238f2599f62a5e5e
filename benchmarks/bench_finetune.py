"""Fine-tuning on a few real frames (issue 14): from scratch against from the synthetic champions.

Needs a project whose default `dvc repro` has run, so that its MLflow store holds the synthetic models:
a `bench_repro.py --keep DIR` clone. There it runs `profiles/finetune.yaml` (the Jacquard samples, its
views, epochs and learning rates) twice as `dvc exp run`: once with every `init_from` set to `none`
(and nothing frozen), once from the versions the champions point to when the benchmark starts (pinned, so
that the first run's promotions cannot move them). It reports each run's wall time and stages, the
held-out accuracies with the frame counts and intervals, the segmenter's IoU on the test frames, the
lineage the fine-tuned versions carry, and which frames trained, validated and tested.

    python benchmarks/bench_finetune.py DIR
"""

from __future__ import annotations

import argparse
import json
import subprocess
from pathlib import Path

import yaml

from maskgd.registry import CHAMPION
from maskgd.tracking import GRASP, GRASP_WHOLE_IMAGE, SEGMENTER, use_store

from common import REPO, context, timed_dvc

PROFILE = REPO / "profiles" / "finetune.yaml"
INIT_FROM = {
    "train_segmenter.init_from": SEGMENTER,
    "train_grasp.init_from.maskgd": GRASP,
    "train_grasp.init_from.whole_image": GRASP_WHOLE_IMAGE,
}


def champions(project: Path) -> dict[str, str]:
    client = use_store(project)
    return {name: str(client.get_model_version_by_alias(name, CHAMPION).version) for name in INIT_FROM.values()}


def profile_arguments(overrides: dict) -> list[str]:
    settings = yaml.safe_load(PROFILE.read_text()) | overrides
    return [f"-S{key}={value if isinstance(value, str) else json.dumps(value)}" for key, value in settings.items()]


def results_of(project: Path, stages: dict, total: float) -> dict:
    evaluation = json.loads((project / "metrics/evaluate.json").read_text())
    tests = {}
    for kind in ("image_wise", "object_wise", "pooled_test"):
        block = evaluation[kind]
        tests[kind] = {
            "images": block["images"],
            **{
                method: {"accuracy": block[method], "right": round(block[method] * block["images"]), "ci95": ci}
                for method, ci in block["ci95"].items()
            },
        }
    trainings = {
        name: json.loads((project / f"metrics/{name}.json").read_text())
        for name in ("train_segmenter", "train_grasp_maskgd", "train_grasp_whole_image")
    }
    return {
        "total_seconds": total,
        "stage_seconds": stages,
        "fit_seconds": {name: metrics["train_seconds"] for name, metrics in trainings.items()},
        "parents": {name: metrics.get("parent") for name, metrics in trainings.items()},
        "segmentation_iou_test": evaluation["segmentation_iou"],
        "tests": tests,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("project", type=Path, help="a project where the default dvc repro has run")
    project = parser.parse_args().project.resolve()
    pinned = champions(project)
    runs = {
        "from_scratch": {key: "none" for key in INIT_FROM}
        | {"train_segmenter.freeze_epochs": 0, "train_grasp.freeze_epochs": 0},
        "fine_tuned": {key: f"models:/{name}/{pinned[name]}" for key, name in INIT_FROM.items()},
    }
    results = {}
    for name, overrides in runs.items():
        # Each experiment starts from the committed workspace, not from the previous one's changes.
        subprocess.run(["git", "checkout", "-q", "--", "."], cwd=project, check=True)
        stages, total, _ = timed_dvc(project, "exp", "run", "-n", f"bench-{name}", *profile_arguments(overrides))
        results[name] = results_of(project, stages, total)
    split = json.loads((project / "data/splits/jacquard_samples/split.json").read_text())
    results["frames"] = {"train": split["train"], "val": split["val"], "test": split["test"]}
    subprocess.run(["git", "checkout", "-q", "--", "."], cwd=project, check=True)
    report = {"benchmark": "fine-tuning on the Jacquard samples", **context(), "parents": pinned, "results": results}
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
