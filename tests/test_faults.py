"""Faults and scale-out as users meet them: a training killed part-way, an interrupted `dvc repro`, and
training with DDP over two CPU processes, each in a tiny copy of the project."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
import yaml

from maskgd.tracking import GRASP_WHOLE_IMAGE, SEGMENTER, use_store

from conftest import TINY_TRAINING, dvc, run, set_param

ENV = os.environ | {
    "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}",
    "DVC_NO_ANALYTICS": "1",
    "MLFLOW_DISABLE_TELEMETRY": "true",
    "CI": "1",
}


def answer_ctrl_c() -> None:
    """In the child before it starts: Ctrl-C does what it does at a terminal. A job started in the
    background of a non-interactive shell (a CI runner's, nohup's) inherits SIGINT ignored, and then
    neither DVC nor the stage would ever see the interruption."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def wait_for(condition, what: str, process: subprocess.Popen, timeout: float = 180.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert process.poll() is None, f"the process ended (status {process.returncode}) before {what}"
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.05)


@pytest.mark.slow  # 37-54 s: a whole training in a subprocess; resuming in-process is in test_segmenter.py
def test_training_killed_part_way_resumes_from_its_last_checkpoint(project, tmp_path):
    for key, value in TINY_TRAINING.items():
        set_param(project, key, value)
    # Killed at the first checkpoint, half-way through the first of 3 epochs: the rest is the resume.
    set_param(project, "train_grasp.max_epochs", 3)
    set_param(project, "train_grasp.val_check_interval", 0.5)
    dvc(project, "repro", "augment")
    stage = [sys.executable, "pipelines/train_grasp.py", "whole_image"]
    last = project / "models/grasp_whole_image/last.ckpt"

    with (tmp_path / "first.log").open("w") as log:
        first = subprocess.Popen(stage, cwd=project, env=ENV, stdout=log, stderr=subprocess.STDOUT)
        # Killed (no chance to clean up) once the first checkpoint is there. Lightning writes it to a
        # temporary file and moves it into place, so a checkpoint that exists is complete.
        wait_for(last.exists, "a checkpoint", first)
        first.send_signal(signal.SIGKILL)
        first.wait()
    assert first.returncode == -signal.SIGKILL, "the training finished before it could be killed"
    saved = torch.load(last, map_location="cpu", weights_only=False)
    assert 0 < saved["global_step"] and saved["epoch"] < 3
    run_id = json.loads((project / "models/grasp_whole_image/fingerprint.json").read_text())["run_id"]

    run(stage, project)
    metrics = json.loads((project / "metrics/train_grasp_whole_image.json").read_text())
    assert metrics["resumed"] is True and metrics["epochs"] == 3
    assert metrics["mlflow_run_id"] == run_id  # the same MLflow run goes on
    assert 0 <= metrics["val_accuracy"] <= 1 and metrics["registered_version"] == 1
    client = use_store(project)
    steps = [m.step for m in client.get_metric_history(run_id, "train/loss_step")]
    assert max(steps) > saved["global_step"]


@pytest.mark.slow  # 20-26 s: a DVC build stopped by Ctrl-C and run again; what runs again is in test_pipeline.py
def test_interrupted_repro_runs_again_cleanly(project, tmp_path):
    """A copy of the built project whose mask_label stage is interrupted after writing its outputs:
    the next repro runs that stage again and records the same bytes the uninterrupted build did."""
    built = yaml.safe_load((project / "dvc.lock").read_text())["stages"]["mask_label"]["outs"]
    shutil.rmtree(project / "data/masks/synthetic")
    # The stage waits, once its outputs are written, until the test has interrupted it: the Ctrl-C
    # always lands mid-stage, however fast the machine.
    stages = yaml.safe_load((project / "dvc.yaml").read_text())
    stages["stages"]["mask_label"]["cmd"] += " && python tests/stage_gate.py"
    (project / "dvc.yaml").write_text(yaml.safe_dump(stages, sort_keys=False))
    gate = tmp_path / "mask_label_waiting"
    command = [sys.executable, "-m", "dvc", "repro", "augment"]
    with (tmp_path / "interrupted.log").open("w") as log:
        interrupted = subprocess.Popen(
            command, cwd=project, env=ENV | {"MASKGD_TEST_GATE": str(gate)}, stdout=log, stderr=subprocess.STDOUT,
            start_new_session=True, preexec_fn=answer_ctrl_c,
        )  # fmt: skip
        wait_for(gate.exists, "the mask_label stage to reach its gate", interrupted)
        os.killpg(interrupted.pid, signal.SIGINT)  # Ctrl-C, as a person stops it
        interrupted.wait(timeout=120)
    assert interrupted.returncode != 0, (tmp_path / "interrupted.log").read_text()
    assert any((project / "data/masks/synthetic").glob("*.png"))  # written, but never recorded in dvc.lock

    again = dvc(project, "repro", "augment")
    assert "Stage 'download' didn't change, skipping" in again  # finished before the interruption: cached
    assert "Running stage 'mask_label'" in again
    assert yaml.safe_load((project / "dvc.lock").read_text())["stages"]["mask_label"]["outs"] == built
    # The same masks as before: what they feed is up to date, not run again.
    assert "Running stage 'augment'" not in again
    assert "Data and pipelines are up to date" in dvc(project, "status", "augment")
    assert "up to date" in dvc(project, "repro", "augment")


@pytest.mark.slow  # about a minute: two ranks of both trainings
def test_training_scales_out_with_ddp_over_two_processes(project):
    for key, value in TINY_TRAINING.items():
        set_param(project, key, value)
    set_param(project, "trainer.devices", 2)
    set_param(project, "trainer.strategy", "ddp")
    result = run([sys.executable, "-m", "dvc", "repro", "train_grasp_whole_image", "train_segmenter"], project)
    log = result.stdout + result.stderr
    assert "MEMBER: 2/2" in log  # Lightning started the second rank
    client = use_store(project)
    for name, metrics_file in ((SEGMENTER, "train_segmenter"), (GRASP_WHOLE_IMAGE, "train_grasp_whole_image")):
        metrics = json.loads((project / f"metrics/{metrics_file}.json").read_text())
        # One run and one registered version per stage: only rank 0 logs and registers.
        experiment = client.get_experiment_by_name(name)
        assert len(client.search_runs([experiment.experiment_id])) == 1
        assert metrics["registered_version"] == 1 and metrics["epochs"] == 1
