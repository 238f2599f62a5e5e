"""The README's main job, timed: `dvc repro` of the default pipeline in a fresh clone of this commit.

Clones the repository (committed files only) into a temporary folder that sees this checkout's
``../shared`` (so that the evaluate stage reads the real frames, as the committed run's does), runs
`dvc repro` there with this interpreter's environment, and reports each stage's wall time (from the
moment DVC starts it to the next), the total, the accuracies the run reached, and the time of a second
`dvc repro` (which must find nothing to do). Set-up (the virtual environment) is not counted: it is already there.

    python benchmarks/bench_repro.py [--keep DIR]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import tempfile
from pathlib import Path

import yaml

from common import context, fresh_clone, timed_dvc

DATA_STAGES = ("download", "mask_label", "split", "augment")


def compare_data_stages(committed: dict | None, clone: Path) -> dict:
    """Whether the data stages wrote what the committed dvc.lock names: per stage, the outputs whose
    hash differs (empty: the same bytes)."""
    ran = yaml.safe_load((clone / "dvc.lock").read_text())["stages"]
    if committed is None:
        return {"committed_lock": False}
    differs = {}
    for stage in DATA_STAGES:
        before = {o["path"]: o["md5"] for o in committed["stages"].get(stage, {}).get("outs", [])}
        after = {o["path"]: o["md5"] for o in ran[stage]["outs"]}
        differs[stage] = sorted(path for path in after if before.get(path) != after[path])
    return {"committed_lock": True, "same": not any(differs.values()), "outputs_that_differ": differs}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "--keep", type=Path, help="clone here and keep it (default: a temporary folder); evaluate reads DIR/../shared"
    )
    args = parser.parse_args()
    # Before cloning: the commit is the one the clone gets, even if the repository moves on meanwhile.
    setting = context()
    with tempfile.TemporaryDirectory() as scratch:
        clone = fresh_clone(args.keep or Path(scratch) / "maskgd")
        committed = clone / "dvc.lock"
        committed_lock = committed.read_text() if committed.exists() else None
        stages, total, _ = timed_dvc(clone, "repro")
        again_stages, again_total, again_log = timed_dvc(clone, "repro")
        lock_check = compare_data_stages(yaml.safe_load(committed_lock) if committed_lock else None, clone)
        changed = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"], cwd=clone, capture_output=True, text=True
        ).stdout.split("\n")
        evaluation = json.loads((clone / "metrics/evaluate.json").read_text())
        trainings = {
            name: json.loads((clone / f"metrics/{name}.json").read_text())["train_seconds"]
            for name in ("train_segmenter", "train_grasp_maskgd", "train_grasp_whole_image")
        }
    results = {
        "total_seconds": total,
        "stage_seconds": stages,
        "fit_seconds": trainings,
        "second_repro_seconds": again_total,
        "second_repro_ran_stages": sorted(again_stages),
        "data_stages_as_committed_lock": lock_check,
        "committed_files_changed_by_the_run": sorted(line[3:] for line in changed if line.strip()),
        "accuracy": {kind: evaluation[kind] for kind in ("image_wise", "object_wise") if kind in evaluation},
        "multi_object": evaluation.get("multi_object"),
        "segmentation_iou": evaluation.get("segmentation_iou"),
    }
    print(json.dumps({"benchmark": "default dvc repro in a fresh clone", **setting, "results": results}, indent=2))


if __name__ == "__main__":
    main()
