"""Rectangle-metric throughput: pairwise exact IoU, and top-1 scoring of whole test sets."""

from __future__ import annotations

import json
import time

import numpy as np

from maskgd.grasp import Grasp, from_array
from maskgd.metrics import jaccard_matrix, top1_accuracy

from common import context


def random_grasps(rng: np.random.Generator, n: int) -> np.ndarray:
    return np.column_stack(
        [
            rng.uniform(200, 440, n),
            rng.uniform(150, 330, n),
            rng.uniform(-90, 90, n),
            rng.uniform(20, 110, n),
            rng.uniform(10, 30, n),
        ]
    )


def timed(function, repeat: int = 3) -> float:
    best = float("inf")
    for _ in range(repeat):
        start = time.perf_counter()
        function()
        best = min(best, time.perf_counter() - start)
    return best


def main() -> None:
    rng = np.random.default_rng(0)
    a, b = random_grasps(rng, 1000), random_grasps(rng, 1000)
    matrix_s = timed(lambda: jaccard_matrix(a, b))
    images = 1000
    predictions: list[Grasp | None] = from_array(random_grasps(rng, images))
    truths = [from_array(random_grasps(rng, 8)) for _ in range(images)]
    top1_s = timed(lambda: top1_accuracy(predictions, truths))
    results = {
        "jaccard_matrix_1000x1000_s": round(matrix_s, 3),
        "pairs_per_s": round(a.shape[0] * b.shape[0] / matrix_s),
        "top1_1000_images_8_truths_s": round(top1_s, 3),
        "images_scored_per_s": round(images / top1_s),
    }
    print(json.dumps({"benchmark": "rectangle metric", **context(), "results": results}, indent=2))


if __name__ == "__main__":
    main()
