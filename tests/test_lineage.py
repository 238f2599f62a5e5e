"""Fine-tuning's start: ``init_from`` resolved to a fixed parent, loaded only where it fits, lineage
recorded, and a part frozen for the first epochs."""

from __future__ import annotations

import re

import lightning as L
import mlflow
import pytest
import torch

from maskgd import cli
from maskgd.lineage import ParentError, resolve_parent
from maskgd.models.detector import DetectorConfig, build_detector
from maskgd.models.weights import WeightsError, apply_weights
from maskgd.registry import CHAMPION, describe, promote
from maskgd.tracking import SEGMENTER, experiment_id, register_pytorch_model, use_store
from maskgd.training.parents import load_parent, parent_state
from maskgd.training.run import FreezeFirstEpochs, TrainerConfig, fit, load_trained
from maskgd.training.segmentation import SegmentationDataModule, SegmenterLitModule

TINY = {"encoder": "vgg11", "width": 0.125, "decoder_channels": [8, 8, 16, 16], "input_size": 48}


def tiny_segmenter(seed: int, **model) -> SegmenterLitModule:
    torch.manual_seed(seed)
    return SegmenterLitModule(model=TINY | model)


def register(root, network, name: str = SEGMENTER, tags: dict[str, str] | None = None) -> str:
    use_store(root)
    with mlflow.start_run(experiment_id=experiment_id(root, name)) as run:
        pass
    return str(register_pytorch_model(root, run.info.run_id, network, name, tags).version)


def validation_loss(module: SegmenterLitModule, prepared_root) -> float:
    trainer = L.Trainer(logger=False, enable_progress_bar=False, enable_model_summary=False)
    return trainer.validate(module, SegmentationDataModule(prepared_root, batch_size=6), verbose=False)[0]["val/loss"]


def test_a_fine_tuning_starts_from_the_version_its_alias_names_now_and_says_so(mlflow_root, prepared_root, capsys):
    client = use_store(mlflow_root)
    parent_module = tiny_segmenter(seed=0)
    first = register(mlflow_root, parent_module.model)
    promote(client, SEGMENTER, first)
    parent = resolve_parent(f"models:/{SEGMENTER}@{CHAMPION}", client)
    assert (parent.uri, parent.version) == (f"models:/{SEGMENTER}/{first}", first)
    assert parent.run_id == client.get_model_version(SEGMENTER, first).run_id
    assert parent.tags() == {
        "parent.init_from": f"models:/{SEGMENTER}@{CHAMPION}",
        "parent.uri": f"models:/{SEGMENTER}/{first}",
        "parent.model": SEGMENTER,
        "parent.version": first,
        "parent.run_id": parent.run_id,
    }
    # The child starts from the parent's weights: its first validation loss is the parent's.
    child = tiny_segmenter(seed=1)
    parents_loss = validation_loss(parent_module, prepared_root)
    assert validation_loss(child, prepared_root) != pytest.approx(parents_loss)
    load_parent(child.model, parent, client)
    assert validation_loss(child, prepared_root) == pytest.approx(parents_loss, abs=1e-6)
    # Registered, the child names its parent, in the registry's listing and in `maskgd models`.
    second = register(mlflow_root, child.model, tags=parent.tags())
    rows = {row["version"]: row for row in describe(client)}
    assert rows[second]["parent"] == f"models:/{SEGMENTER}/{first}" and rows[first]["parent"] is None
    assert cli.main(["models", "--root", str(mlflow_root)]) == 0
    assert re.search(rf"{SEGMENTER}\s+{second} .* {SEGMENTER}/{first} ", capsys.readouterr().out)
    # The alias moves: the same init_from now names the other version.
    promote(client, SEGMENTER, second)
    assert resolve_parent(f"models:/{SEGMENTER}@{CHAMPION}", client).uri == f"models:/{SEGMENTER}/{second}"
    assert resolve_parent(f"models:/{SEGMENTER}/{first}", client).uri == f"models:/{SEGMENTER}/{first}"


def test_what_cannot_be_a_parent_is_refused_by_name(mlflow_root):
    client = use_store(mlflow_root)
    assert resolve_parent("none", client) is None
    with pytest.raises(ParentError, match="maskgd-nothing"):
        resolve_parent("models:/maskgd-nothing@champion", client)
    with pytest.raises(ParentError, match="models:/NAME@ALIAS"):
        resolve_parent(f"models:/{SEGMENTER}/champion/1", client)
    with pytest.raises(ParentError, match="no checkpoint"):
        resolve_parent(str(mlflow_root / "missing.ckpt"), client)


def test_a_checkpoint_parent_is_fixed_by_its_hash(tmp_path):
    module = tiny_segmenter(seed=0)
    path = tmp_path / "best.ckpt"
    torch.save({"state_dict": {f"model.{k}": v for k, v in module.model.state_dict().items()}}, path)
    parent = resolve_parent(str(tmp_path))  # a stage's folder: its best.ckpt
    assert parent.uri == str(path.resolve()) and len(parent.sha256) == 64
    child = tiny_segmenter(seed=1)
    load_parent(child.model, parent)
    for key, value in module.model.state_dict().items():
        torch.testing.assert_close(child.model.state_dict()[key], value)
    path.write_bytes(path.read_bytes() + b"\0")  # rewritten after it was resolved
    with pytest.raises(ParentError, match="changed since"):
        parent_state(parent)


def test_a_parent_of_another_architecture_is_refused_with_what_differs():
    colour_only = tiny_segmenter(seed=0, inputs="rgb").model.state_dict()
    with pytest.raises(WeightsError, match=r"encoder\.features\.0\.weight: parent \[8, 3, 3, 3\], .*rgb / rgbh"):
        apply_weights(tiny_segmenter(seed=0, inputs="rgbh").model, colour_only, "models:/maskgd-segmenter/1", "parent")
    small = dict(depth=18, image_size=64, anchor_sizes=(8.0, 16.0, 32.0))
    nineteen = build_detector(DetectorConfig(**small, angle_bins=19)).state_dict()
    refused = r"models:/maskgd-grasp/2: .*cls_score\.weight: parent \[20, 512\].*angle_bins"
    with pytest.raises(WeightsError, match=refused):
        twelve = build_detector(DetectorConfig(**small, angle_bins=12))
        apply_weights(twelve, nineteen, "models:/maskgd-grasp/2", "parent")
    with pytest.raises(WeightsError, match="missing from the parent"):
        apply_weights(build_detector(DetectorConfig(**small)), {}, "empty.ckpt", "parent")


class Snapshots(L.Callback):
    def on_train_epoch_end(self, trainer, module) -> None:
        self.taken = getattr(self, "taken", []) + [
            {name: p.detach().clone() for name, p in module.model.named_parameters()}
        ]


def test_a_frozen_part_waits_for_its_epoch(prepared_root):
    module = tiny_segmenter(seed=0)
    start = {name: p.detach().clone() for name, p in module.model.named_parameters()}
    snapshots = Snapshots()
    L.Trainer(
        max_epochs=2,
        limit_train_batches=2,
        limit_val_batches=1,
        callbacks=[FreezeFirstEpochs("model.encoder", 1), snapshots],
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
    ).fit(module, SegmentationDataModule(prepared_root, batch_size=4))

    def moved(after: dict, before: dict, prefix: str) -> bool:
        return any(not torch.equal(after[k], before[k]) for k in after if k.startswith(prefix))

    first, second = snapshots.taken
    assert not moved(first, start, "encoder.") and moved(first, start, "decoder.")
    assert moved(second, first, "encoder.")  # thawed: it trains with the rest, in the same optimizer


@pytest.mark.parametrize(
    "mode, epochs, kept, keep",
    [("min", 1, False, "best"), ("max", 1, True, "best"), ("min", 0, True, "best"), ("min", 0, True, "last")],
)
def test_a_fine_tuning_keeps_its_parent_unless_an_epoch_beats_it_on_validation(
    prepared_root, tmp_path, mode, epochs, kept, keep
):
    # Training lowers the validation loss from these random weights: monitored for its minimum an epoch
    # beats the start; monitored for its maximum (as though lower were worse) none does. With no epoch
    # (max_epochs 0, trainable: none) nothing can beat it, whichever weights are kept.
    module = tiny_segmenter(seed=0)
    start = {name: p.detach().clone() for name, p in module.model.state_dict().items()}
    result = fit(
        module,
        SegmentationDataModule(prepared_root, batch_size=6),
        tmp_path,
        settings={"mode": mode},
        trainer_config=TrainerConfig(),
        max_epochs=epochs,
        monitor="val/loss",
        mode=mode,
        start_competes=True,
        keep=keep,
    )
    chosen = load_trained(SegmenterLitModule, tmp_path).model.state_dict()
    assert result.kept_start is kept and result.best_checkpoint == tmp_path / "best.ckpt"
    assert all(torch.equal(chosen[k], start[k]) for k in start) is kept
    assert result.start_score == pytest.approx(validation_loss(tiny_segmenter(seed=0), prepared_root))
    assert result.figures(2, "models:/x/1")["kept_parent"] is kept and not (tmp_path / "start.ckpt").exists()


def test_validating_the_parent_first_leaves_the_training_as_it_would_be_without(prepared_root, tmp_path):
    def last_weights(start_competes: bool) -> dict[str, torch.Tensor]:
        module = tiny_segmenter(seed=0)
        folder = tmp_path / str(start_competes)
        fit(
            module,
            SegmentationDataModule(prepared_root, batch_size=6, seed=0),
            folder,
            settings={},
            trainer_config=TrainerConfig(),
            max_epochs=1,
            monitor="val/loss",
            mode="min",
            start_competes=start_competes,
        )
        return torch.load(folder / "last.ckpt", map_location="cpu", weights_only=False)["state_dict"]

    checked, unchecked = last_weights(True), last_weights(False)
    assert all(torch.equal(checked[k], unchecked[k]) for k in unchecked)
