"""One training step of the grasp detector, as the train_grasp stage takes it, and where its time goes.

Builds the detector of params.yaml's ``train_grasp.model`` once as it stands and once per variant
given with ``--variant KEY=VALUE[,KEY=VALUE...]`` (model keys; ``anchor_sizes`` as ``16/32/64``),
and times training steps (forward, backward, the stage's fused AdamW) of one batch of the stage's size
on each, in the precision the stage resolves on this machine (``trainer.precision``), alternating, so
that the machine's drift falls on all alike; then the PyTorch profiler's self time per step of NMS,
RoIAlign's backward, the convolutions and the backbone's share. The inputs are fixed random views of
the augment stage's size with grasp-sized boxes: a step's time does not depend on what the image
shows, only on how many proposals survive NMS, which is highest for an untrained network like this.

    python benchmarks/bench_detector_step.py --variant image_size=160,anchor_sizes=10/20/40 [--steps 20]
        [--precision 32-true]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import statistics
import time
from collections import defaultdict

import torch
import yaml
from torch.profiler import ProfilerActivity, profile

from maskgd.training.grasping import GraspLitModule
from maskgd.training.run import TrainerConfig, adamw

from common import REPO, context

PROFILED = {"nms": "torchvision::nms", "roi_align_backward": "torchvision::_roi_align_backward"}


def batch(size: int, view: int, seed: int = 0) -> tuple[list[torch.Tensor], list[dict[str, torch.Tensor]]]:
    generator = torch.Generator().manual_seed(seed)
    images = [torch.rand(3, view, view, generator=generator) for _ in range(size)]
    targets = []
    for _ in range(size):
        corners = torch.rand(5, 2, generator=generator) * (view - 40) + 10
        targets.append(
            {
                "boxes": torch.cat([corners, corners + torch.tensor([25.0, 12.0])], 1),
                "labels": torch.randint(1, 20, (5,), generator=generator),
            }
        )
    return images, targets


def parse_variant(text: str) -> dict:
    """``image_size=160,anchor_sizes=10/20/40`` -> ``{"image_size": 160, "anchor_sizes": [10, 20, 40]}``."""
    variant = {}
    for item in text.split(","):
        key, value = item.split("=", 1)
        variant[key] = [yaml.safe_load(v) for v in value.split("/")] if "/" in value else yaml.safe_load(value)
    return variant


class Stepper:
    def __init__(self, model_params: dict, lr: float, bf16: bool) -> None:
        torch.manual_seed(0)
        self.module = GraspLitModule(model=model_params).train()
        self.optimizer = adamw(self.module.parameters(), lr, weight_decay=1e-4)
        self.bf16 = bf16

    def __call__(self, images, targets) -> None:
        torch.manual_seed(1)  # the same anchors and RoIs sampled every step
        autocast = torch.autocast("cpu", dtype=torch.bfloat16) if self.bf16 else contextlib.nullcontext()
        with autocast:
            loss = sum(self.module.model(images, targets).values())
        self.optimizer.zero_grad()
        loss.backward()
        self.optimizer.step()


def profiled_ms(stepper: Stepper, images, targets, steps: int) -> dict[str, float]:
    with profile(activities=[ProfilerActivity.CPU]) as profiler:
        for _ in range(steps):
            stepper(images, targets)
    self_ms = {event.key: event.self_cpu_time_total / 1000 / steps for event in profiler.key_averages()}
    shares = {name: self_ms.get(key, 0.0) for name, key in PROFILED.items()}
    shares["convolutions"] = sum(ms for key, ms in self_ms.items() if "convolution" in key)
    shares["all"] = sum(self_ms.values())
    return {name: round(ms, 1) for name, ms in shares.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--variant", action="append", default=[], type=parse_variant)
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--precision", help="as trainer.precision (default: params.yaml's); 32-true: float32")
    args = parser.parse_args()
    params = yaml.safe_load((REPO / "params.yaml").read_text())
    stage = params["train_grasp"]
    trainer = params["trainer"] | ({"precision": args.precision} if args.precision else {})
    precision = TrainerConfig(**trainer).on_this_machine().precision
    view = params["augment"]["size"]
    configurations = {"params.yaml": stage["model"]}
    for variant in args.variant:
        configurations[json.dumps(variant)] = stage["model"] | variant
    steppers = {
        name: Stepper(model, stage["lr"], bf16=precision.startswith("bf16")) for name, model in configurations.items()
    }
    images, targets = batch(stage["batch_size"], view)
    times = defaultdict(list)
    for round_index in range(args.steps + 3):  # three warm-up rounds
        for name, stepper in steppers.items():
            start = time.perf_counter()
            stepper(images, targets)
            if round_index >= 3:
                times[name].append(time.perf_counter() - start)
    results = {
        name: {
            "median_step_ms": round(1000 * statistics.median(times[name]), 1),
            "profiler_self_ms_per_step": profiled_ms(stepper, images, targets, steps=5),
        }
        for name, stepper in steppers.items()
    }
    print(
        json.dumps(
            {
                "benchmark": "grasp detector training step (CPU)",
                **context(),
                "precision": precision,
                "batch": stage["batch_size"],
                "view_px": view,
                "steps_timed": args.steps,
                "results": results,
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
