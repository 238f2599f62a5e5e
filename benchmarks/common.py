"""What every benchmark prints beside its figures: the command, the commit and the machine."""

from __future__ import annotations

import argparse
import os
import platform
import re
import statistics
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import torch
import yaml

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"


def _cpu_model() -> str:
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.exists():
        for line in cpuinfo.read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    return platform.processor() or "unknown CPU"


def calibration_ms(repeats: int = 20) -> float:
    """A fixed workload timed on this machine in this run: the median of a ResNet-18 forward at 256 px,
    batch 1, after a warm-up. Times measured elsewhere compare after dividing by it."""
    from torchvision.models import resnet18

    model = resnet18().eval()
    image = torch.rand(1, 3, 256, 256, generator=torch.Generator().manual_seed(0))
    times = []
    with torch.no_grad():
        for i in range(repeats + 3):
            start = time.perf_counter()
            model(image)
            if i >= 3:
                times.append(time.perf_counter() - start)
    return round(1000 * statistics.median(times), 1)


def fresh_clone(destination: Path, see_shared: bool = True) -> Path:
    """Clone this repository's committed files to ``destination``. With ``see_shared`` the clone sees this
    checkout's ``../shared`` (the real frames the evaluate stage and the tests read there, and skip where
    they are absent): linked beside it unless one is there already."""
    subprocess.run(["git", "clone", "-q", str(REPO), str(destination)], check=True)
    beside = destination.parent / "shared"
    if see_shared and SHARED.exists() and not beside.exists():
        beside.symlink_to(SHARED)
    return destination


def clone_env(clone: Path) -> dict[str, str]:
    """The environment to run a clone's stages with: this interpreter's tools, the clone's library."""
    return os.environ | {
        "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}",
        "PYTHONPATH": str(clone / "src"),  # the clone's library, not an editable install's
        "DVC_NO_ANALYTICS": "1",
        "MLFLOW_DISABLE_TELEMETRY": "true",
        "CI": "1",
    }


def context() -> dict:
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True, text=True).stdout
    dirty = subprocess.run(
        ["git", "status", "--porcelain", "--untracked-files=no"], cwd=REPO, capture_output=True, text=True
    ).stdout
    return {
        "command": " ".join([Path(sys.executable).name, *sys.argv]),
        "commit": commit.strip() + ("-dirty" if dirty.strip() else ""),
        "machine": f"{_cpu_model()}, {os.cpu_count()} cores, {platform.machine()}",
        "python": platform.python_version(),
        "torch": torch.__version__,
        "torch_threads": torch.get_num_threads(),
        # Machine speed, measured beside the figures: a ResNet-18 forward at 256 px, batch 1.
        "calibration_resnet18_256px_ms": calibration_ms(),
    }


STAGE = re.compile(r"Running stage '([^']+)'")


def timed_dvc(clone: Path, *args: str) -> tuple[dict[str, float], float, str]:
    """Run ``dvc ARGS`` in ``clone`` (``repro``, ``exp run ...``): each stage's wall time (from the moment
    DVC starts it to the next), the total, and the log."""
    env = clone_env(clone)
    start = time.perf_counter()
    process = subprocess.Popen(
        [sys.executable, "-m", "dvc", *args], cwd=clone, env=env, stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    stages, current, began, log = {}, None, start, []
    for line in process.stdout:
        log.append(line)
        found = STAGE.search(line)
        if found:
            now = time.perf_counter()
            if current:
                stages[current] = round(now - began, 1)
            current, began = found.group(1), now
    if process.wait() != 0:
        raise SystemExit(f"dvc {' '.join(args)} failed:\n" + "".join(log[-40:]))
    total = time.perf_counter() - start
    if current:
        stages[current] = round(time.perf_counter() - began, 1)
    return stages, round(total, 1), "".join(log)


def right_by_shape(shapes: list[str], successes) -> dict[str, str]:
    """Per synthetic shape, the views a method got right: ``{"mug": "15/20", ...}``."""
    by_shape: dict[str, list[bool]] = {}
    for shape, success in zip(shapes, successes, strict=True):
        by_shape.setdefault(shape, []).append(bool(success))
    return {shape: f"{sum(s)}/{len(s)}" for shape, s in sorted(by_shape.items())}


def trained_project(description: str) -> tuple[Path, dict, dict[str, torch.nn.Module]]:
    """For a benchmark that reads the models of a project whose default pipeline has run (``--project``):
    the folder, its params and its two trained detectors (``maskgd`` and ``whole_image``)."""
    from maskgd.training.grasping import GraspLitModule
    from maskgd.training.run import load_trained

    parser = argparse.ArgumentParser(description=description, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--project", type=Path, required=True)
    project = parser.parse_args().project
    params = yaml.safe_load((project / "params.yaml").read_text())
    detectors = {
        name: load_trained(GraspLitModule, project / "models" / folder).model
        for name, folder in (("maskgd", "grasp"), ("whole_image", "grasp_whole_image"))
    }
    return project, params, detectors


@contextmanager
def workspace_kept(project: Path) -> Iterator[None]:
    """Run experiments in ``project`` and leave it as it was: its tracked files (a `bench_repro.py --keep`
    clone's run is its uncommitted dvc.lock and metrics), the outputs that dvc.lock names, and the
    registry's aliases (an experiment's evaluate stage promotes its versions), so that a later
    benchmark on it reads its own models and starts from its own champions."""
    from maskgd.tracking import use_store  # MLflow: only for the benchmarks that run experiments

    # A commit object of the tracked changes, the workspace untouched; empty where there are none.
    snapshot = subprocess.run(["git", "stash", "create"], cwd=project, check=True, capture_output=True, text=True)
    client = use_store(project)
    names = [model.name for model in client.search_registered_models()]
    aliases = {name: client.get_registered_model(name).aliases for name in names}  # searches leave them out
    try:
        yield
    finally:
        subprocess.run(["git", "checkout", "-q", snapshot.stdout.strip() or "HEAD", "--", "."], cwd=project, check=True)
        subprocess.run(["git", "reset", "-q"], cwd=project, check=True)  # checked out from a commit: unstaged again
        dvc = [sys.executable, "-m", "dvc", "checkout", "-q", "--force"]
        subprocess.run(dvc, cwd=project, env=clone_env(project), check=True)
        for name, kept in aliases.items():
            for alias in set(client.get_registered_model(name).aliases) - set(kept):
                client.delete_registered_model_alias(name, alias)
            for alias, version in kept.items():
                client.set_registered_model_alias(name, alias, str(version))
