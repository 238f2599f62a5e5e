"""The headline accuracies over training seeds: which differences between runs are real.

Runs the training and evaluation stages again with each seed (both training stages' ``seed``) as DVC
experiments in a clone whose data stages are done (``--clone``, e.g. the folder ``bench_repro.py
--keep`` left), or in a fresh clone of this commit after a full ``dvc repro``; the data stages are
cached, so only the models change. Prints each seed's figures and their mean, standard deviation and
range. The clone is left as it was found: its files, models and registry aliases (an experiment's
evaluate stage may promote a seed's models, which a later fine-tuning would then start from). Not part
of the default run: about 10 minutes a seed on 2 CPU cores.

    python benchmarks/bench_seeds.py [--clone DIR] [--seeds 0 1 2]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from common import clone_env, context, fresh_clone, workspace_kept

# (block of metrics/evaluate.json, method): the figures whose spread a reader needs.
HEADLINE = [
    (block, method)
    for block in ("image_wise", "object_wise", "background_shift")
    for method in ("maskgd", "maskgd_gt_mask", "whole_image", "heuristic", "heuristic_gt_mask")
] + [("multi_object", "maskgd"), ("multi_object", "whole_image_on_target")]
# The sets of real frames the default params.yaml names (evaluate.real_frames), each a block of its own.
REAL_FRAME_SETS = ("jacquard", "cornell")


def run_seed(clone: Path, seed: int) -> dict:
    command = [
        sys.executable, "-m", "dvc", "exp", "run", "-n", f"seed{seed}",
        "-S", f"train_segmenter.seed={seed}", "-S", f"train_grasp.seed={seed}",
    ]  # fmt: skip
    start = time.perf_counter()
    result = subprocess.run(command, cwd=clone, env=clone_env(clone), capture_output=True, text=True)
    if result.returncode != 0:
        raise SystemExit(f"seed {seed}: dvc exp run failed:\n{result.stdout[-3000:]}\n{result.stderr[-3000:]}")
    metrics = json.loads((clone / "metrics/evaluate.json").read_text())
    figures = {f"{block}.{method}": metrics.get(block, {}).get(method) for block, method in HEADLINE}
    figures["segmentation_iou"] = metrics.get("segmentation_iou")
    figures["segmentation_iou_background_shift"] = metrics.get("segmentation_iou_background_shift")
    for name in REAL_FRAME_SETS:
        real = metrics.get("real_frames", {}).get(name, {})
        figures[f"real_frames.{name}.maskgd"] = real.get("maskgd")
        figures[f"segmentation_iou_real_frames.{name}"] = real.get("segmentation_iou")
    return {"seed": seed, "seconds": round(time.perf_counter() - start, 1), "figures": figures}


def spread(runs: list[dict]) -> dict:
    summary = {}
    for key in runs[0]["figures"]:
        values = [r["figures"][key] for r in runs if r["figures"][key] is not None]
        if values:
            summary[key] = {
                "mean": round(statistics.mean(values), 4),
                "stdev": round(statistics.stdev(values), 4) if len(values) > 1 else 0.0,
                "min": min(values),
                "max": max(values),
            }
    return summary


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--clone", type=Path, help="a clone whose `dvc repro` is done (default: make one)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        clone = args.clone
        if clone is None:
            clone = fresh_clone(Path(scratch) / "maskgd")
            subprocess.run([sys.executable, "-m", "dvc", "repro"], cwd=clone, env=clone_env(clone), check=True)
        with workspace_kept(clone):  # a --clone stays as it was: its outputs, models and champions
            runs = [run_seed(clone, seed) for seed in args.seeds]
    print(
        json.dumps(
            {"benchmark": "headline figures over training seeds", **context(), "runs": runs, "spread": spread(runs)},
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
