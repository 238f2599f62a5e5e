"""What every benchmark prints beside its figures: the command, the commit and the machine."""

from __future__ import annotations

import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

import torch

REPO = Path(__file__).resolve().parents[1]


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
