"""The test suite, timed as CI runs it: `.ci/run` in a fresh clone of this commit, on a fresh machine's terms.

Clones the repository (committed files only) into a temporary folder and runs its `.ci/run` there: `make
test` (which first builds the clone's own virtual environment from the pinned packages, as a new machine
must) and then `make test-slow`. Reports each lane's pytest figures (tests passed, failed and deselected,
seconds, its slowest tests), the whole run's wall time with the set-up in it, its exit status, and the
calibration figure before and after (the host's speed can move while it runs). The clone sees the real
frames of this checkout's ``../shared``, linked beside it where none is there (the tests that read them
are skipped, and counted, where it is absent). Nothing else should run on the machine meanwhile: the figure is a time.

    python benchmarks/bench_suite.py [--keep DIR] [--log FILE]
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import tempfile
import time
from pathlib import Path

from common import calibration_ms, context, fresh_clone

LANE = re.compile(r"^== lane \d of \d: (\S+ \S+)", re.MULTILINE)
SUMMARY = re.compile(r"^=+ (.+) in ([\d.]+)s(?: \([\d:]+\))? =+$", re.MULTILINE)
DURATION = re.compile(r"^([\d.]+)s (call|setup|teardown)\s+(\S+)$", re.MULTILINE)
COUNT = re.compile(r"(\d+) (passed|failed|deselected|skipped|errors?)\b")


def lane_figures(log: str, slowest: int = 5) -> dict[str, dict]:
    """Per lane of a `.ci/run` log (named by its command, ``make test``): pytest's counts and seconds
    from its summary line, and its ``slowest`` durations (``--durations``), largest first."""
    markers = list(LANE.finditer(log))
    lanes = {}
    for marker, following in zip(markers, [*markers[1:], None], strict=True):
        text = log[marker.end() : following.start() if following else len(log)]
        summary = SUMMARY.search(text)
        if summary is None:
            lanes[marker.group(1)] = {"finished": False}
            continue
        counts = {kind: int(n) for n, kind in COUNT.findall(summary.group(1))}
        durations = [(float(s), f"{phase} {test}") for s, phase, test in DURATION.findall(text)]
        lanes[marker.group(1)] = {
            "finished": True,
            **counts,
            "pytest_seconds": float(summary.group(2)),
            "slowest": [f"{seconds:.2f}s {test}" for seconds, test in sorted(durations, reverse=True)[:slowest]],
        }
    return lanes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "--keep", type=Path, help="clone here and keep it (default: a temporary folder); tests read DIR/../shared"
    )
    parser.add_argument("--log", type=Path, help="write the whole `.ci/run` log here")
    args = parser.parse_args()
    setting = context()  # before cloning: the commit is the one the clone gets
    with tempfile.TemporaryDirectory() as scratch:
        clone = fresh_clone(args.keep or Path(scratch) / "maskgd")
        start = time.perf_counter()
        ci = subprocess.run(
            [str(clone / ".ci/run")], cwd=clone, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
        )
        seconds = round(time.perf_counter() - start, 1)
    log = ci.stdout
    if args.log:
        args.log.write_text(log)
    results = {
        "exit_status": ci.returncode,
        "ci_seconds": seconds,
        "lanes": lane_figures(log),
        "calibration_after_ms": calibration_ms(),
    }
    print(
        json.dumps({"benchmark": "the test suite, .ci/run in a fresh clone", **setting, "results": results}, indent=2)
    )


if __name__ == "__main__":
    main()
