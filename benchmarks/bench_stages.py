"""Wall time of DVC stages on the current params.yaml: `dvc repro --force --single-item STAGE` each.

Run it in the repository after a first `dvc repro` (so each stage's inputs exist); it re-runs each
named stage alone, which rewrites that stage's outputs with the same content.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time

from common import REPO, context


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("stages", nargs="+")
    args = parser.parse_args()
    results = {}
    for stage in args.stages:
        start = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "dvc", "repro", "--force", "--single-item", stage],
            cwd=REPO,
            check=True,
            capture_output=True,
        )
        results[stage] = round(time.perf_counter() - start, 1)
    print(json.dumps({"benchmark": "dvc stages (seconds)", **context(), "results": results}, indent=2))


if __name__ == "__main__":
    main()
