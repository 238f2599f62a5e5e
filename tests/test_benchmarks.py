"""The benchmarks' own helpers: the fresh clone they time in, the figures they read off a CI log, and the
clone they leave after experiments."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import lightning as L
import numpy as np
import pytest
import torch
import yaml

from maskgd.baselines import principal_axis_grasp
from maskgd.data.prepared import read_view
from maskgd.grasp import as_array
from maskgd.tracking import use_store
from maskgd.training.run import TrainerConfig, fit, load_trained
from maskgd.training.segmentation import MONITOR, SegmentationDataModule, SegmenterLitModule

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import bench_finetune  # noqa: E402
import bench_heuristic  # noqa: E402
import bench_knobs  # noqa: E402
import bench_real_frames  # noqa: E402
import bench_suite  # noqa: E402
import common  # noqa: E402
import compare_knobs  # noqa: E402


@pytest.fixture
def shared(tmp_path, monkeypatch):
    """A ``../shared`` of the checkout's, somewhere else than where the clone goes."""
    folder = tmp_path / "checkout_side" / "shared"
    folder.mkdir(parents=True)
    monkeypatch.setattr(common, "SHARED", folder)
    return folder


def test_a_fresh_clone_holds_the_committed_files_and_sees_the_shared_folder(tmp_path, shared):
    clone = common.fresh_clone(tmp_path / "scratch" / "maskgd")
    assert (clone / "dvc.yaml").is_file() and (clone / ".git").is_dir()
    assert (clone.parent / "shared").resolve() == shared.resolve()


def test_a_fresh_clone_leaves_a_shared_folder_already_beside_it(tmp_path, shared):
    own = tmp_path / "scratch" / "shared"
    own.mkdir(parents=True)
    common.fresh_clone(tmp_path / "scratch" / "maskgd")
    assert not own.is_symlink()
    common.fresh_clone(tmp_path / "bare" / "maskgd", see_shared=False)
    assert not (tmp_path / "bare" / "shared").exists()


LOG = """== lane 1 of 2: make test (the default suite)
.venv/bin/ruff check .
============================= slowest 3 durations ==============================
36.70s call     tests/test_pipeline.py::test_resume
23.90s call     tests/test_predict.py::test_serve
0.50s setup    tests/test_frames.py::test_read
=============== 263 passed, 8 deselected in 357.55s (0:05:57) ================
== lane 2 of 2: make test-slow (the tests marked slow)
tests/test_pipeline.py ..
"""


def test_each_lane_of_a_ci_log_gives_its_counts_seconds_and_slowest_tests():
    lanes = bench_suite.lane_figures(LOG, slowest=2)
    assert lanes["make test"] == {
        "finished": True,
        "passed": 263,
        "deselected": 8,
        "pytest_seconds": 357.55,
        "slowest": ["36.70s call tests/test_pipeline.py::test_resume", "23.90s call tests/test_predict.py::test_serve"],
    }
    assert lanes["make test-slow"] == {"finished": False}  # a lane cut off before pytest's summary


def _run(cwd: Path, *command: str) -> None:
    subprocess.run(command, cwd=cwd, check=True, capture_output=True, env=common.clone_env(cwd))


def test_experiments_leave_the_clone_as_its_own_run_left_it(tmp_path):
    """A `bench_repro.py --keep` clone's run is uncommitted: its tracked files, the outputs they name and
    its champions come back after the experiments, which check the committed files out, write outputs
    of their own and promote their versions."""
    dvc, git = (sys.executable, "-m", "dvc"), ("git", "-c", "user.name=t", "-c", "user.email=t@t")
    _run(tmp_path, *git, "init", "-q")
    _run(tmp_path, *dvc, "init", "-q")
    data = tmp_path / "data.txt"
    data.write_text("committed")
    _run(tmp_path, *dvc, "add", "-q", "data.txt")
    _run(tmp_path, *git, "add", "-A")
    _run(tmp_path, *git, "commit", "-q", "-m", "committed")
    data.write_text("the clone's run")
    _run(tmp_path, *dvc, "add", "-q", "data.txt")
    run_record = (tmp_path / "data.txt.dvc").read_text()
    client = use_store(tmp_path)
    client.create_registered_model("maskgd-grasp")
    for _ in range(2):
        client.create_model_version("maskgd-grasp", source=(tmp_path / "model").as_uri())
    client.set_registered_model_alias("maskgd-grasp", "champion", "1")
    with common.workspace_kept(tmp_path):
        _run(tmp_path, *git, "checkout", "-q", "--", ".")
        data.write_text("an experiment")
        _run(tmp_path, *dvc, "add", "-q", "data.txt")
        client.set_registered_model_alias("maskgd-grasp", "champion", "2")
        client.set_registered_model_alias("maskgd-grasp", "challenger", "2")
    assert (tmp_path / "data.txt.dvc").read_text() == run_record
    assert data.read_text() == "the clone's run"
    status = subprocess.run(["git", "status", "--porcelain"], cwd=tmp_path, capture_output=True, text=True).stdout
    assert " M data.txt.dvc" in status.splitlines()  # uncommitted, as the run left it
    aliases = client.get_registered_model("maskgd-grasp").aliases
    assert {alias: str(version) for alias, version in aliases.items()} == {"champion": "1"}


def test_the_last_weights_of_a_training_that_ran_no_epoch_are_its_start(tmp_path):
    trained, kept = tmp_path / "grasp", tmp_path / "segmenter"
    for folder, names in ((trained, ("best.ckpt", "last.ckpt")), (kept, ("best.ckpt",))):
        folder.mkdir()
        for name in names:
            (folder / name).write_bytes(b"")
    assert bench_real_frames.stage_checkpoint(trained, "last.ckpt") == trained / "last.ckpt"
    assert bench_real_frames.stage_checkpoint(kept, "last.ckpt") == kept / "best.ckpt"
    assert bench_real_frames.stage_checkpoint(kept, "best.ckpt") == kept / "best.ckpt"


def test_each_heuristic_rectangle_is_paired_with_the_default_on_the_same_views():
    bar = np.zeros((160, 160), dtype=bool)
    bar[75:85, 50:110] = True  # a 60 x 10 bar: the heuristic closes across it, at its centre
    part = {"truths": [[principal_axis_grasp(bar, opening=20, jaw=10)]], "target_masks": [bar]}
    results = bench_heuristic.compare_sizes({"real:bars": (part, ["bar"])}, [(20, 10), (60, 40)], default=(20, 10))
    sizes = results["real:bars"]["sizes"]
    assert results["real:bars"]["views"] == 1 and results["real:bars"]["objects"] == 1
    assert sizes["20x10"] == {"accuracy": 1.0, "right": 1, "minus_default": [0.0, 0.0, 0.0]}
    # Jaccard 200 / 2400 with the label: a miss, one view fewer than the default's.
    assert sizes["60x40"]["right"] == 0 and sizes["60x40"]["minus_default"] == [-1.0, -1.0, -1.0]


def test_a_knobs_augment_setting_changes_the_augment_section_or_its_augmentation():
    params = {"augment": {"copies": 3, "size": 160, "augmentation": {"rotate": 180, "flip": False}}}
    changes = bench_knobs.augment_changes(params, {"copies": 5, "rotate": 90})
    assert changes == {"copies": 5, "augmentation": {"rotate": 90}}
    assert bench_knobs.augment_changes(params, {"flip": True}) == {"augmentation": {"flip": True}}
    assert bench_knobs.merged(params, {"augment": changes})["augment"] == {
        "copies": 5, "size": 160, "augmentation": {"rotate": 90, "flip": False}
    }  # fmt: skip


def test_a_knob_is_fitted_and_kept_as_its_stage_fits_and_keeps_it(prepared_root, tmp_path):
    tiny = {"encoder": "vgg11", "width": 0.125, "decoder_channels": [8, 8, 16, 16]}
    params = {"trainer": {"accelerator": "cpu", "devices": 1, "precision": "32-true"}}

    def fitted(checkpoint: str):
        L.seed_everything(0)
        module, data = SegmenterLitModule(model=tiny, lr=3e-3), SegmentationDataModule(prepared_root, batch_size=6)
        return bench_knobs.trained(
            module, data, params, {"max_epochs": 3}, checkpoint, tmp_path / checkpoint, monitor=MONITOR
        )

    L.seed_everything(0)
    module, data = SegmenterLitModule(model=tiny, lr=3e-3), SegmentationDataModule(prepared_root, batch_size=6)
    stage = fit(module, data, tmp_path / "stage", {"as": "the stage"}, TrainerConfig(), max_epochs=3, monitor=MONITOR)
    kept = load_trained(SegmenterLitModule, stage.best_checkpoint)
    for checkpoint, expected in (
        ("best", kept),
        ("last", load_trained(SegmenterLitModule, tmp_path / "stage/last.ckpt")),
    ):
        module, figures = fitted(checkpoint)
        for ours, theirs in zip(module.state_dict().values(), expected.state_dict().values(), strict=True):
            torch.testing.assert_close(ours, theirs, rtol=0, atol=0)
        saved = torch.load(
            stage.best_checkpoint if checkpoint == "best" else tmp_path / "stage/last.ckpt", weights_only=False
        )
        assert figures["epoch_kept"] == saved["epoch"] + 1 and figures["kept"] == checkpoint
    assert figures["epoch_kept"] == 3


def _fine_tuning(hits: dict[str, list[bool]]) -> dict:
    """A bench_finetune.py column: frames 0-3 of objects a, a, b, b and each method's hits."""
    frames = [("f0", "a"), ("f1", "a"), ("f2", "b"), ("f3", "b")]
    return {"per_frame": [[f, o, {m: h[i] for m, h in hits.items()}] for i, (f, o) in enumerate(frames)]}


def test_a_fine_tuning_is_paired_with_zero_shot_and_the_whole_image_detector_frame_by_frame():
    run = {"held_out": _fine_tuning({"maskgd": [True, True, True, False], "whole_image": [True, False, True, False]})}
    zero_shot = _fine_tuning({"maskgd": [True, True, True, False], "whole_image": [False, False, False, False]})
    differences = bench_finetune.paired_differences(run, zero_shot)
    assert differences["maskgd_minus_zero_shot"] == [0.0, 0.0, 0.0]
    assert differences["maskgd_minus_whole_image"][0] == 25.0
    assert differences["whole_image_minus_zero_shot"][0] == 50.0


def test_two_fine_tunings_pair_on_their_held_out_frames_per_run_and_method():
    base = {"results": {"fine_tuned": {"held_out": _fine_tuning({"maskgd": [True, False, False, True]})}}}
    other = {"results": {"fine_tuned": {"held_out": _fine_tuning({"maskgd": [True, True, False, True]})}}}
    a, b, objects = compare_knobs.paired_rows([base], [other])["fine_tuned:maskgd"]
    assert (sum(a), sum(b), objects) == (2.0, 3.0, ["a", "a", "b", "b"])


def _knob_run(world: dict[str, list[bool]], real: dict[str, list[bool]]) -> dict:
    """A bench_knobs.py output: per world reading its views' hits (views v0-v3 of objects 1, 1, 2, 2) and
    per set of validation frames its frames' (f0-f1 of object a)."""
    views = [("v0", "1"), ("v1", "1"), ("v2", "2"), ("v3", "2")]
    figures = {
        name: {"val": {"per_view": [[k, o, hit] for (k, o), hit in zip(views, hits, strict=True)]}}
        for name, hits in world.items()
    }
    figures["real_validation"] = {
        name: {"per_frame": [[f"f{i}", "a", hit] for i, hit in enumerate(hits)]} for name, hits in real.items()
    }
    return {"figures": figures}


def test_knob_runs_pair_at_each_crop_of_the_world_and_of_the_real_frames():
    base = _knob_run({"world": [1, 1, 0, 0], "world@448": [0, 0, 0, 0]}, {"cornell": [1, 0], "cornell@448": [0, 0]})
    other = _knob_run({"world": [1, 1, 1, 0], "world@448": [1, 0, 1, 0]}, {"cornell": [1, 1], "cornell@448": [1, 0]})
    rows = compare_knobs.paired_rows([base], [other])
    assert set(rows) == {"world", "world@448", "real:cornell", "real:cornell@448"}
    assert [sum(rows["world@448"][k]) for k in (0, 1)] == [0.0, 2.0]
    assert rows["world@448"][2] == ["1", "1", "2", "2"]
    assert [sum(rows["real:cornell@448"][k]) for k in (0, 1)] == [0.0, 1.0]


def test_the_world_is_framed_again_at_another_crop_from_its_own_frames(data_project):
    crop = yaml.safe_load((data_project / "params.yaml").read_text())["datasets"]["synthetic"]["crop"]
    prepared = data_project / "data/prepared/synthetic"
    same, wider = bench_knobs.reframed_parts(data_project, crop), bench_knobs.reframed_parts(data_project, crop + 96)
    assert set(same) == set(bench_knobs.WORLD_PARTS) and sum(len(records) for records, _ in same.values()) > 0
    for part, (records, data) in same.items():
        views = [read_view(prepared / part, record) for record in records]
        for view, image, truths in zip(views, data["images"], data["truths"], strict=True):
            np.testing.assert_array_equal(image, view.image)  # the augment stage's own framing, again
            np.testing.assert_allclose(as_array(truths), as_array(view.grasps), atol=1e-3)
        # A wider crop shows the same objects smaller.
        areas = [(a.sum(), b.sum()) for a, b in zip(data["true_masks"], wider[part][1]["true_masks"], strict=True)]
        assert all(smaller < area for area, smaller in areas if area)
