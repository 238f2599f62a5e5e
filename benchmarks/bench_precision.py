"""Training precision on this machine: a training step of the default segmenter and detector in float32
and under bf16 autocast, and what `trainer.precision: auto` picks here.

Each model is built from params.yaml as its training stage builds it and trained by Lightning for
a few steps on random views of the default size (the detector's targets: one grasp a view, as the
synthetic scenes give); the figure is the median wall time of a step (forward, loss, backward,
optimizer) after warm-up steps. Without AVX512-BF16 or AMX the CPU emulates bf16, and the
`auto` setting exists because that is slower than float32.

    python benchmarks/bench_precision.py [--steps 12]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import lightning as L
import torch
import yaml
from torch.utils.data import DataLoader

from maskgd.grasp import Grasp, as_array, to_detection_targets
from maskgd.models.segmenter import INPUTS
from maskgd.training.grasping import GraspLitModule, collate
from maskgd.training.run import TrainerConfig, native_bf16
from maskgd.training.segmentation import SegmenterLitModule

from common import REPO, context

WARM_UP = 3


class StepTimes(L.Callback):
    def __init__(self) -> None:
        self.seconds: list[float] = []

    def on_train_batch_start(self, *args) -> None:
        self._began = time.perf_counter()

    def on_train_batch_end(self, *args) -> None:
        self.seconds.append(time.perf_counter() - self._began)


def step_ms(module: L.LightningModule, loader: DataLoader, precision: str, steps: int) -> float:
    times = StepTimes()
    trainer = L.Trainer(
        accelerator="cpu", devices=1, precision=precision, max_steps=WARM_UP + steps, logger=False,
        enable_checkpointing=False, enable_progress_bar=False, enable_model_summary=False, callbacks=[times],
    )  # fmt: skip
    trainer.fit(module, train_dataloaders=loader)
    return round(1000 * statistics.median(times.seconds[WARM_UP:]), 1)


def segmenter_views(params: dict, count: int) -> list[tuple[torch.Tensor, torch.Tensor]]:
    stage = params["train_segmenter"]
    channels = INPUTS[stage["model"].get("inputs", "rgb")]
    size = params["augment"]["size"]
    generator = torch.Generator().manual_seed(0)
    masks = torch.zeros(count, 1, size, size)
    masks[:, :, size // 4 : 3 * size // 4, size // 3 : 2 * size // 3] = 1.0
    return list(zip(torch.rand(count, channels, size, size, generator=generator), masks, strict=True))


def detector_views(params: dict, count: int) -> list:
    size, bins = params["augment"]["size"], params["train_grasp"]["model"]["angle_bins"]
    generator = torch.Generator().manual_seed(0)
    views = []
    for index in range(count):
        grasp = Grasp(size / 2, size / 2, -90.0 + 180.0 * index / count, 40.0, 16.0)
        labels, boxes = to_detection_targets(as_array([grasp]), bins)
        target = {"boxes": torch.from_numpy(boxes).float(), "labels": torch.from_numpy(labels)}
        views.append((torch.rand(3, size, size, generator=generator), target, index))
    return views


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=12, help="timed steps after the warm-up")
    steps = parser.parse_args().steps
    params = yaml.safe_load((REPO / "params.yaml").read_text())
    setting = context()
    segmenter, grasp = params["train_segmenter"], params["train_grasp"]
    models = {
        "segmenter": (
            lambda: SegmenterLitModule(model=segmenter["model"], lr=segmenter["lr"]),
            DataLoader(segmenter_views(params, 64), segmenter["batch_size"], shuffle=True),
        ),
        "detector": (
            lambda: GraspLitModule.from_settings(grasp),
            DataLoader(detector_views(params, 64), grasp["batch_size"], shuffle=True, collate_fn=collate),
        ),
    }
    results = {}
    for name, (build, loader) in models.items():
        results[name] = {}
        for precision in ("32-true", "bf16-mixed"):
            L.seed_everything(0)
            results[name][precision] = step_ms(build(), loader, precision, steps)
        results[name]["bf16_over_fp32"] = round(results[name]["bf16-mixed"] / results[name]["32-true"], 2)
    cpuinfo = Path("/proc/cpuinfo")
    flags = set(cpuinfo.read_text().split()) if cpuinfo.exists() else set()
    cpu = {
        "avx512_bf16": "avx512_bf16" in flags,
        "amx_bf16": "amx_bf16" in flags,
        "native_bf16": native_bf16("cpu"),
        "auto_picks": TrainerConfig(precision="auto").on_this_machine().precision,
    }
    report = {"benchmark": "training step ms by precision", **setting, "cpu": cpu, "ms_per_step": results}
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
