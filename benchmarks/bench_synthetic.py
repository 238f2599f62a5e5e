"""Synthetic dataset generation throughput (target: 1,000 images in under a minute here): each table
family alone, and the default's six training families drawn together."""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from pathlib import Path

from maskgd.data.synthetic import BACKGROUND_FAMILIES, SyntheticConfig, generate

from common import context


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--images", type=int, default=1000)
    parser.add_argument("--workers", type=int, nargs="+", default=[2])
    args = parser.parse_args()
    results = []
    default = tuple(family for family in BACKGROUND_FAMILIES if family != "stone")
    for backgrounds in [default, *((family,) for family in BACKGROUND_FAMILIES)]:
        for workers in args.workers:
            out = Path(tempfile.mkdtemp()) / "synthetic"
            start = time.perf_counter()
            generate(out, SyntheticConfig(images=args.images, backgrounds=backgrounds, workers=workers))
            seconds = time.perf_counter() - start
            size = sum(p.stat().st_size for p in out.rglob("*") if p.is_file())
            shutil.rmtree(out.parent)
            results.append(
                {
                    "backgrounds": ",".join(backgrounds),
                    "workers": workers,
                    "images": args.images,
                    "seconds": round(seconds, 1),
                    "images_per_s": round(args.images / seconds, 1),
                    "mb": round(size / 2**20),
                }
            )
    print(json.dumps({"benchmark": "synthetic generation", **context(), "results": results}, indent=2))


if __name__ == "__main__":
    main()
