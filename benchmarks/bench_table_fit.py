"""Time of the table fit (:func:`maskgd.table.fit_table`) with its RANSAC batched, as the library runs it,
against the same fit on :func:`skimage.measure.ransac`, and whether the two give the same surface.

On the depth of the 61 official Cornell frames and the 28 Jacquard samples in ../shared/realdata and,
with ``--root`` a checkout that ran ``dvc repro``, its synthetic test views (the views the pipeline's
latency is timed on). No label is read. Each set is timed twice in alternation, the faster kept.

    python benchmarks/bench_table_fit.py --root CLONE
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from skimage.measure import ransac

import maskgd.table
from maskgd.data.images import read_depth

from common import SHARED, calibration_ms, context

CORNELL = SHARED / "realdata" / "cornell_01_XiongCaiyu_Tensorrt-robotic-grasping"
JACQUARD = SHARED / "realdata" / "jacquard_samples_SteveHao74_ggcnn_shahao" / "Jacquard_Samples"


def skimage_consensus(terms: np.ndarray, depths: np.ndarray, band: float, trials: int) -> np.ndarray | None:
    """What the fit ran before its RANSAC was batched: scikit-image's, with the same seed."""
    model, inliers = ransac(
        (terms, depths), maskgd.table.Surface, terms.shape[1], band, max_trials=trials, rng=maskgd.table._SEED
    )
    return None if model is None else inliers


def fits(depths: list[np.ndarray], consensus) -> tuple[float, list[np.ndarray]]:
    """Milliseconds a fit and the surfaces, with ``consensus`` as the fit's RANSAC."""
    library = maskgd.table._consensus
    maskgd.table._consensus = consensus
    try:
        start = time.perf_counter()
        surfaces = [maskgd.table.fit_table(depth).coefficients for depth in depths]
        return 1000 * (time.perf_counter() - start) / len(depths), surfaces
    finally:
        maskgd.table._consensus = library


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--root", type=Path, help="a checkout whose data/prepared/synthetic holds test views")
    root = parser.parse_args().root
    sets = {
        "cornell_frames": sorted(CORNELL.rglob("pcd*d.tiff")),
        "jacquard_samples": sorted(JACQUARD.rglob("*_perfect_depth.tiff")),
    }
    if root is not None:
        sets["synthetic_test_views"] = sorted((root / "data/prepared/synthetic/test_image_wise/depth").glob("*.tiff"))
    report = {"benchmark": "table fit: batched RANSAC against scikit-image's", **context()}
    report["calibration_resnet18_256px_ms"] = calibration_ms()
    for name, paths in sets.items():
        if not paths:
            raise FileNotFoundError(f"no depth images for {name}")
        depths = [read_depth(path) for path in paths]
        batched, reference = [], []
        for _ in range(2):
            batched.append(fits(depths, maskgd.table._consensus))
            reference.append(fits(depths, skimage_consensus))
        report[name] = {
            "frames": len(depths),
            "batched_ms": round(min(ms for ms, _ in batched), 1),
            "skimage_ms": round(min(ms for ms, _ in reference), 1),
            "same_surfaces": all(np.array_equal(a, b) for a, b in zip(batched[0][1], reference[0][1], strict=True)),
        }
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
