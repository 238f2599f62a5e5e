"""Two settings of ``bench_knobs.py``, paired: the difference each made on the same views of the other
world and on the same real validation frames, with an interval that resamples objects; or two settings
of ``bench_finetune.py`` (its outputs per fold, in the same order of folds) on the same held-out frames.

Give each setting's outputs in the same order of training seeds (``--base`` the default's, ``--other``
the change's). The seeds are pooled view by view: a world view or a real frame counts once per seed, and
the bootstrap resamples whole objects, so that an object's views in every seed stay together (an object,
not a view or a seed, is what is independent). The figure is the detector's top-1 accuracy (``grasp``:
on the world's views whitened with their true masks, and with the project's segmenter's) or the
segmenter's mask IoU on the world and the project's detector's top-1 on the world's views whitened by
its masks (``segmenter``), and Mask-GD's hits on the real frames.

    python benchmarks/compare_knobs.py --base base_s0.json base_s1.json --other flip_s0.json flip_s1.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from maskgd.metrics import paired_difference

from common import context


def paired_rows(base: list[dict], other: list[dict]) -> dict[str, tuple[list, list, list]]:
    """Per measure (``world``, ``world_predicted``, ``real:<set>``, each ``@<crop>`` too; for ``bench_finetune.py``,
    ``<run>:<method>`` on the held-out frames), the two settings' values on the same views and seeds (or
    folds), and each view's object, from per-seed outputs of ``bench_knobs.py`` or ``bench_finetune.py``."""
    measures: dict[str, tuple[list, list, list]] = {}
    for seed, (first, second) in enumerate(zip(base, other, strict=True)):
        pairs = _held_out(first, second) if "results" in first else _per_view(first["figures"], second["figures"])
        for name, (a, b) in pairs.items():
            if a.keys() != b.keys():
                raise ValueError(f"{name}, seed {seed}: the two runs scored different views")
            values = measures.setdefault(name, ([], [], []))
            for key, (obj, value) in a.items():
                values[0].append(value)
                values[1].append(b[key][1])
                values[2].append(obj)
    return measures


def _per_view(first: dict, second: dict) -> dict[str, tuple[dict, dict]]:
    views = {}
    # The detector's on true and on predicted masks (``world``, ``world_predicted``), at other crops too
    # (``world@240``).
    for name in sorted(key for key in first.keys() & second.keys() if key.startswith("world")):
        if all(_has_views(f.get(name)) for f in (first, second)):
            views[name] = tuple(_world(f[name]) for f in (first, second))
    for name in first.get("real_validation", {}).keys() & second.get("real_validation", {}).keys():
        views[f"real:{name}"] = tuple(
            {frame: (obj, float(hit)) for frame, obj, hit in f["real_validation"][name]["per_frame"]}
            for f in (first, second)
        )
    return views


def _held_out(first: dict, second: dict) -> dict[str, tuple[dict, dict]]:
    """Each run and method of two ``bench_finetune.py`` outputs, frame by frame on the held-out frames."""
    views = {}
    for run in first["results"].keys() & second["results"].keys():
        columns = [output["results"][run].get("held_out", {}).get("per_frame") for output in (first, second)]
        if None in columns:
            continue
        for method in columns[0][0][2]:
            views[f"{run}:{method}"] = tuple(
                {frame: (obj, float(hits[method])) for frame, obj, hits in column} for column in columns
            )
    return views


def _has_views(world: dict | None) -> bool:
    """Whether a run scored the world view by view (outputs before ``per_view`` have only the means)."""
    return bool(world) and all("per_view" in figures for part, figures in world.items() if part != "all")


def _world(world: dict) -> dict:
    return {
        (part, key): (obj, float(value))
        for part, figures in world.items()
        if part != "all"
        for key, obj, value in figures["per_view"]
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--base", type=Path, nargs="+", required=True, help="the default's outputs, one per seed")
    parser.add_argument("--other", type=Path, nargs="+", required=True, help="the change's, the seeds in that order")
    args = parser.parse_args()
    if len(args.base) != len(args.other):
        parser.error("--base and --other need one output per seed each, as many of one as of the other")
    base = [json.loads(path.read_text()) for path in args.base]
    other = [json.loads(path.read_text()) for path in args.other]
    results = {}
    for name, (a, b, objects) in paired_rows(base, other).items():
        difference, low, high = paired_difference(b, a, groups=objects)
        results[name] = {
            "base": round(sum(a) / len(a), 4),
            "other": round(sum(b) / len(b), 4),
            "other_minus_base": [round(difference, 4), round(low, 4), round(high, 4)],
            "views": len(a),
            "objects": len(set(objects)),
        }
    header = {"benchmark": "two settings, paired", **context(), "changed": [o.get("changed") for o in other]}
    print(json.dumps(header | {"results": results}, indent=1))


if __name__ == "__main__":
    main()
