"""Augmentation throughput: one augmented training view (affine + brightness + crop + resize) per call."""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

from maskgd.augment import AugmentConfig, ViewConfig, augment, build_augmenter, make_view
from maskgd.data import read_cornell
from maskgd.data.synthetic import SyntheticConfig, generate

from common import context


def main() -> None:
    root = Path(tempfile.mkdtemp()) / "synthetic"
    generate(root, SyntheticConfig(images=50, backgrounds=2))
    samples = list(read_cornell(root))
    augmenter = build_augmenter(AugmentConfig(), seed=0)
    view_config = ViewConfig()
    copies = 8
    start = time.perf_counter()
    for sample in samples:
        for _ in range(copies):
            rgb, depth, mask, grasps = augment(augmenter, sample.rgb, sample.depth, sample.mask, sample.grasps)
            make_view(rgb, depth, mask, grasps, view_config)
    seconds = time.perf_counter() - start
    views = len(samples) * copies
    results = {
        "views": views,
        "seconds": round(seconds, 2),
        "views_per_s": round(views / seconds, 1),
        "source": "640x480 RGB + depth + mask",
        "view": f"{view_config.size}x{view_config.size}",
    }
    print(json.dumps({"benchmark": "augmentation", **context(), "results": results}, indent=2))


if __name__ == "__main__":
    main()
