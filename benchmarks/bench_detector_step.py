"""One training step of the grasp detector, as the train_grasp stage takes it, and where its time goes.

Builds the detector of params.yaml's ``train_grasp.model`` twice: once with torchvision's values of
the two knobs that cost most on a CPU (2,000 anchors into the proposal network's NMS, RoIAlign at
2 x 2 samples per bin), once with the cheaper ones (1,000 anchors, 1 sample per bin), and times bf16-autocast
training steps (forward, backward, the stage's AdamW) of one batch of the stage's size on both,
alternating, so that the machine's drift falls on both alike; then one AdamW step, fused (as the
stages take it) and PyTorch's default per-tensor loop; then the PyTorch profiler's self time of
NMS, RoIAlign's backward and the convolutions, per step. The inputs are fixed random views with
grasp-sized boxes: the time of a step does not depend on what the image shows, only on how many
proposals survive NMS, which is highest for an untrained network like this one.

    python benchmarks/bench_detector_step.py [--steps 20]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections import defaultdict

import torch
import yaml
from torch.profiler import ProfilerActivity, profile

from maskgd.training.grasping import GraspLitModule
from maskgd.training.run import adamw

from common import REPO, context

TORCHVISION_KNOBS = {"rpn_pre_nms_top_n_train": 2000, "roi_sampling_ratio": 2}
CHEAPER_KNOBS = {"rpn_pre_nms_top_n_train": 1000, "roi_sampling_ratio": 1}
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


class Stepper:
    def __init__(self, model_params: dict, lr: float) -> None:
        torch.manual_seed(0)
        self.module = GraspLitModule(model=model_params).train()
        self.optimizer = adamw(self.module.parameters(), lr, weight_decay=1e-4)

    def __call__(self, images, targets) -> None:
        torch.manual_seed(1)  # the same anchors and RoIs sampled every step
        with torch.autocast("cpu", dtype=torch.bfloat16):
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


def optimizer_step_ms(parameters: list[torch.Tensor], fused: bool, steps: int) -> float:
    """The median time of one AdamW step over ``parameters`` (their gradients set), fused or
    PyTorch's default per-tensor loop."""
    optimizer = torch.optim.AdamW(parameters, 1e-3, weight_decay=1e-4, fused=fused or None)
    times = []
    for index in range(steps + 3):
        start = time.perf_counter()
        optimizer.step()
        if index >= 3:
            times.append(time.perf_counter() - start)
    return round(1000 * statistics.median(times), 1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=20)
    args = parser.parse_args()
    params = yaml.safe_load((REPO / "params.yaml").read_text())
    stage = params["train_grasp"]
    view = params["augment"]["size"]
    configurations = {
        "torchvision's: pre-NMS 2000, sampling ratio 2": stage["model"] | TORCHVISION_KNOBS,
        "pre-NMS 1000, sampling ratio 1": stage["model"] | CHEAPER_KNOBS,
    }
    steppers = {name: Stepper(model, stage["lr"]) for name, model in configurations.items()}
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
            "profiler_self_ms_per_step": profiled_ms(stepper, images, targets, steps=8),
            **{key: configurations[name][key] for key in CHEAPER_KNOBS},
        }
        for name, stepper in steppers.items()
    }
    parameters = [p.detach().clone() for p in next(iter(steppers.values())).module.parameters()]
    for parameter in parameters:
        parameter.grad = torch.randn_like(parameter)
    optimizer_ms = {
        "adamw_default_loop": optimizer_step_ms(parameters, fused=False, steps=args.steps),
        "adamw_fused (the stages')": optimizer_step_ms(parameters, fused=True, steps=args.steps),
    }
    print(
        json.dumps(
            {
                "benchmark": "grasp detector training step (bf16 autocast, CPU)",
                **context(),
                "batch": stage["batch_size"],
                "view_px": view,
                "steps_timed": args.steps,
                "results": results,
                "optimizer_step_ms": optimizer_ms,
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
