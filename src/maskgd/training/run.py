"""Fitting a LightningModule the project's way: resumable checkpoints, Lightning's strategies, MLflow.

Checkpoints go to a stage's checkpoint folder: ``best.ckpt``, the weights the training keeps (the
epoch best by the monitored validation metric, or the last epoch) and ``last.ckpt`` (the end of the
latest epoch). A fine-tuning validates its parent first and ``best.ckpt`` holds the parent's
weights unless an epoch beats them. A run interrupted part-way resumes from ``last.ckpt`` when the folder's
``fingerprint.json`` says it was made with the same settings and data, continuing the same MLflow
run; otherwise the folder is cleared and training starts afresh. A checkpoint that cannot be read
(half-written when the process died) is set aside as ``*.corrupt`` with a warning, never deleted.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import shutil
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import lightning as L
import numpy as np
import torch
from lightning.pytorch.callbacks import BaseFinetuning, Callback, ModelCheckpoint
from lightning.pytorch.loggers import MLFlowLogger
from lightning.pytorch.plugins.precision import MixedPrecision
from lightning.pytorch.utilities import rank_zero_only
from lightning.pytorch.utilities.seed import isolate_rng

log = logging.getLogger(__name__)
FINGERPRINT = "fingerprint.json"
START = "start.ckpt"


# oneDNN's instruction sets below AVX512_CORE_BF16: capped to one of them (ONEDNN_MAX_CPU_ISA), its
# convolutions emulate bf16 whatever the CPU has, and a training step ran 10-16x slower than in
# float32 on an AVX512-BF16 EPYC (benchmarks/bench_precision.py; ATen's own cap changed nothing).
_ONEDNN_WITHOUT_BF16 = {"SSE41", "AVX", "AVX2", "AVX2_VNNI", "AVX2_VNNI_2", "AVX512_CORE", "AVX512_CORE_VNNI"}


def _on_gpu(accelerator: str) -> bool:
    return accelerator in ("gpu", "cuda") or (accelerator == "auto" and torch.cuda.is_available())


def native_bf16(accelerator: str) -> bool:
    """Whether bf16 autocast runs natively on ``accelerator``: a CUDA GPU that supports it, or a CPU
    with AVX512-BF16 or AMX that oneDNN may use. Other CPUs emulate it, and a training step runs 2-3x
    slower than in float32 (benchmarks/bench_precision.py)."""
    if _on_gpu(accelerator):
        return torch.cuda.is_available() and torch.cuda.is_bf16_supported()
    if accelerator not in ("cpu", "auto"):
        return False
    cap = os.environ.get("ONEDNN_MAX_CPU_ISA", os.environ.get("DNNL_MAX_CPU_ISA", "")).upper()
    if cap in _ONEDNN_WITHOUT_BF16:
        return False
    # PyTorch's own CPU probes (private, so an absent one counts as no support).
    probes = ("_is_avx512_bf16_supported", "_is_amx_tile_supported")
    return any(getattr(torch.cpu, probe, lambda: False)() for probe in probes)


@dataclass(frozen=True)
class TrainerConfig:
    """Passed straight to ``lightning.Trainer``: scale out with ``devices``, ``strategy`` (``ddp``)
    and ``num_nodes``. ``precision``: Lightning's (``32-true``, ``bf16-mixed``, ...) or ``auto``,
    bf16 autocast where the machine runs it natively and float32 elsewhere (:meth:`on_this_machine`)."""

    accelerator: str = "cpu"
    devices: int | str = 1
    strategy: str = "auto"
    num_nodes: int = 1
    precision: str = "32-true"

    def on_this_machine(self) -> TrainerConfig:
        """This configuration with ``precision: auto`` made concrete for this machine."""
        if self.precision != "auto":
            return self
        return replace(self, precision="bf16-mixed" if native_bf16(self.accelerator) else "32-true")

    def trainer_arguments(self) -> dict:
        """``lightning.Trainer``'s arguments: a mixed precision becomes :class:`ValidatedInFloat32`."""
        arguments = asdict(self)
        if self.precision in ("16-mixed", "bf16-mixed"):
            device = "cuda" if _on_gpu(self.accelerator) else "cpu"
            arguments["plugins"] = [ValidatedInFloat32(arguments.pop("precision"), device)]
        return arguments


class ValidatedInFloat32(MixedPrecision):
    """Lightning's mixed precision for the training steps, float32 for validation: the evaluate stage
    and ``maskgd predict`` run the weights in float32, so the checkpoint is chosen, and a parent kept,
    on the figure the weights score there (validated in bf16 the committed run's detector got 42 of its
    48 validation views, in float32 43: the figure its stage reported)."""

    @contextlib.contextmanager
    def val_step_context(self):
        yield


@dataclass(frozen=True)
class FitResult:
    """``is_global_zero``: this process is rank 0 (under DDP every rank returns from :func:`fit`;
    only rank 0 should register models and write outputs). ``start_score``: the monitored figure of
    the starting weights, when they competed (None otherwise); ``kept_start``: no epoch beat them, so
    ``best_checkpoint`` holds them."""

    best_checkpoint: Path
    run_id: str | None
    resumed: bool
    seconds: float
    epochs: int
    precision: str
    is_global_zero: bool = True
    start_score: float | None = None
    kept_start: bool = False

    def figures(self, registered_version: int, parent: str | None) -> dict:
        """What a training stage's metrics say of its fit, after its own validation figures: epochs,
        seconds, precision, whether it resumed, its MLflow run, the version it registered and the
        parent it started from (None: from scratch)."""
        return {
            "epochs": self.epochs,
            "train_seconds": round(self.seconds, 1),
            "precision": self.precision,
            "resumed": self.resumed,
            "mlflow_run_id": self.run_id,
            "registered_version": registered_version,
            "parent": parent,
            "parent_val_score": None if self.start_score is None else round(self.start_score, 4),
            "kept_parent": self.kept_start,
        }


def fingerprint(settings: dict) -> str:
    return hashlib.sha256(json.dumps(settings, sort_keys=True, default=str).encode()).hexdigest()


def _resume_state(checkpoint_dir: Path, print_: str, clear_stale: bool = True) -> tuple[Path | None, str | None]:
    """The checkpoint and MLflow run to resume, when the folder holds a matching, readable one;
    otherwise the folder's checkpoints are removed (when ``clear_stale``)."""
    state_path = checkpoint_dir / FINGERPRINT
    last = checkpoint_dir / "last.ckpt"
    if state_path.exists() and last.exists():
        state = json.loads(state_path.read_text())
        if state.get("fingerprint") == print_:
            try:
                torch.load(last, map_location="cpu", weights_only=False)
            except Exception as error:  # a half-written file from a killed run
                if not clear_stale:
                    return None, None
                last.replace(last.with_suffix(".ckpt.corrupt"))
                log.warning(
                    "%s: unreadable checkpoint set aside as %s (%s); starting afresh",
                    last,
                    last.with_suffix(".ckpt.corrupt").name,
                    error,
                )
            else:
                return last, state.get("run_id")
    if clear_stale:
        for stale in checkpoint_dir.glob("*.ckpt"):
            stale.unlink()
    return None, None


class FreezeFirstEpochs(BaseFinetuning):
    """Keep the module's ``part`` (e.g. ``model.encoder``) frozen for the first ``epochs`` epochs of a
    fine-tuning, then train it with the rest.

    Its parameters stay in the optimizer all along (a frozen one has no gradient, so AdamW and SGD
    leave it be), so when it thaws it follows the same learning-rate schedule as the others rather
    than joining as a new, unscheduled parameter group. Thawing is decided from the epoch, so a
    resumed run thaws where an unbroken one would.
    """

    def __init__(self, part: str, epochs: int) -> None:
        super().__init__()
        self.part, self.epochs = part, epochs

    def freeze_before_training(self, pl_module: L.LightningModule) -> None:
        if self.epochs > 0:
            self.freeze(pl_module.get_submodule(self.part))

    def finetune_function(self, pl_module: L.LightningModule, epoch: int, optimizer) -> None:
        if epoch >= self.epochs:
            self.make_trainable(pl_module.get_submodule(self.part))


class ValidationSummary(Callback):
    """One line per validation when there is no progress bar, so CI logs say how training goes."""

    def on_validation_end(self, trainer: L.Trainer, module: L.LightningModule) -> None:
        if trainer.sanity_checking or not trainer.is_global_zero:
            return
        metrics = " ".join(
            f"{k}={float(v):.4f}"
            for k, v in sorted(trainer.callback_metrics.items())
            if k.startswith(("val/", "train/loss"))
        )
        print(f"epoch {trainer.current_epoch} step {trainer.global_step}: {metrics}", flush=True)


def log_epoch_overlay(module: L.LightningModule, render: Callable[[], np.ndarray]) -> None:
    """Log ``render()`` as this epoch's overlay picture to the module's MLflow run, from rank 0 only
    and not during the sanity check (``render`` is not called otherwise)."""
    logger = module.logger
    if logger is None or not hasattr(logger, "run_id") or module.trainer.sanity_checking or module.global_rank != 0:
        return
    logger.experiment.log_image(logger.run_id, render(), artifact_file=f"overlays/epoch_{module.current_epoch:03d}.png")


def set_appearance_epoch(module: L.LightningModule) -> None:
    """At a training epoch's start: the training views' appearance changes are drawn for this epoch,
    so a resumed run draws what an unbroken one would (:class:`~maskgd.augment.AppearanceChanges`)."""
    train_set = getattr(getattr(module.trainer, "datamodule", None), "train_set", None)
    if train_set is not None:
        train_set.appearance.epoch = module.current_epoch


def adamw(parameters, lr: float, weight_decay: float) -> torch.optim.AdamW:
    """AdamW as both trainings use it: fused (one multi-threaded kernel per tensor, on a CPU too),
    2.4x faster a step than PyTorch's default per-tensor loop for the detector here
    (``benchmarks/bench_detector_step.py``)."""
    return torch.optim.AdamW(parameters, lr=lr, weight_decay=weight_decay, fused=True)


def to_uint8_image(image: torch.Tensor) -> np.ndarray:
    """A ``(3, H, W)`` 0-1 tensor as an ``(H, W, 3)`` uint8 picture."""
    return (image.permute(1, 2, 0).float().cpu().numpy() * 255).astype(np.uint8)


class CheckpointError(ValueError):
    """A checkpoint that is missing or cannot be read; the message names the file."""


def load_trained(module_class: type[L.LightningModule], path: Path) -> L.LightningModule:
    """A trained module from its checkpoint (or a folder holding ``best.ckpt``), on the CPU and in
    eval mode, without fetching the pretrained weights it started from."""
    path = Path(path)
    if path.is_dir():
        path = path / "best.ckpt"
    if not path.is_file():
        raise CheckpointError(f"{path}: no checkpoint here")
    try:
        return module_class.load_from_checkpoint(path, map_location="cpu", initial_weights=False).eval()
    except Exception as error:  # truncated, another module's, not a checkpoint at all
        raise CheckpointError(f"{path}: not a readable {module_class.__name__} checkpoint ({error})") from error


def interactive() -> bool:
    """A progress bar for a person at a terminal; plain logs in CI and pipes."""
    return sys.stderr.isatty() and not os.environ.get("CI")


def make_logger(
    root: Path, experiment: str, run_name: str, tags: dict[str, str], run_id: str | None = None
) -> MLFlowLogger:
    """Lightning's MLflow logger on the project's store (never its file-store default), continuing
    ``run_id`` when given."""
    # MLflow takes seconds to import: only where a stage logs, not where one loads a checkpoint (segment).
    from maskgd.tracking import artifact_location, experiment_id, tracking_uri

    experiment_id(root, experiment)
    return MLFlowLogger(
        experiment_name=experiment,
        run_name=run_name,
        tracking_uri=tracking_uri(root),
        tags=tags,
        artifact_location=artifact_location(root, experiment),
        run_id=run_id,
    )


#: The weights a training keeps (:func:`fit`'s ``keep``).
KEEP = ("best", "last")


def fit(
    module: L.LightningModule,
    datamodule: L.LightningDataModule,
    checkpoint_dir: Path,
    settings: dict,
    trainer_config: TrainerConfig,
    max_epochs: int,
    monitor: str,
    mode: str = "max",
    make_logger: Callable[[str | None], MLFlowLogger] | None = None,
    callbacks: tuple[Callback, ...] = (),
    start_competes: bool = False,
    keep: str = "best",
    **trainer_kwargs,
) -> FitResult:
    """Fit ``module``, resuming where an interrupted identical run stopped.

    ``keep``: which weights ``best.ckpt`` holds at the end, the epoch with the best ``monitor``
    (``best``) or the last epoch (``last``).
    ``make_logger(run_id)`` builds the MLflow logger, continuing ``run_id`` when resuming (None: a
    new run); without it nothing is logged. ``callbacks`` join the checkpointing ones. With
    ``start_competes`` (a fine-tuning: ``module`` holds its parent's weights) the starting weights are
    validated first and are the result unless an epoch's validation beats them, so that a fine-tuning
    on a few frames cannot hand back a model worse on its own validation frames than where it began.
    """
    if keep not in KEEP:
        raise ValueError(f"keep must be one of {KEEP}, got {keep!r}")
    checkpoint_dir.mkdir(parents=True, exist_ok=True)
    trainer_config = trainer_config.on_this_machine()
    # A run resumes only in the precision it began in: ``auto`` may resolve otherwise on another machine.
    settings = settings | {"precision": trainer_config.precision}
    print_ = fingerprint(settings)
    # Under DDP the launcher starts this script again for the other ranks (after rank 0 got here):
    # they read the same resume state, and only rank 0 creates the MLflow run and writes the folder.
    rank_zero = rank_zero_only.rank == 0
    resume_from, run_id = _resume_state(checkpoint_dir, print_, clear_stale=rank_zero)
    logger = make_logger(run_id) if make_logger is not None else None
    run_id = logger.run_id if logger is not None else None
    if logger is not None:
        logger.log_hyperparams({"trainer_precision": trainer_config.precision})
    if rank_zero:
        (checkpoint_dir / FINGERPRINT).write_text(
            json.dumps({"fingerprint": print_, "run_id": run_id, "settings": settings}, indent=2, default=str) + "\n"
        )
    # The end of every epoch, what a killed run resumes from: Lightning's own ``save_last`` copies only
    # the checkpoints its monitor keeps, so it would hold the best epoch, not the last.
    saving = [ModelCheckpoint(dirpath=checkpoint_dir, filename="last", save_on_train_epoch_end=True)]
    if keep == "best":
        best = ModelCheckpoint(dirpath=checkpoint_dir, filename="best", monitor=monitor, mode=mode)
        saving.append(best)
    if not interactive():
        saving.append(ValidationSummary())
    trainer = L.Trainer(
        max_epochs=max_epochs,
        logger=logger if logger is not None else False,
        callbacks=[*saving, *callbacks],
        enable_progress_bar=interactive(),
        enable_model_summary=interactive(),
        log_every_n_steps=10,
        **trainer_config.trainer_arguments(),
        **trainer_kwargs,
    )
    start = time.perf_counter()
    start_score = None
    if start_competes:
        # The random state is restored so that the training is the one it would be without the check.
        # Validation outside fitting saves no checkpoint, so the start is saved by hand.
        with isolate_rng():
            start_score = float(trainer.validate(module, datamodule=datamodule, verbose=False)[0][monitor])
        trainer.save_checkpoint(checkpoint_dir / START)
    trainer.fit(module, datamodule=datamodule, ckpt_path=resume_from)
    if keep == "last":
        score = trainer.callback_metrics.get(monitor)
        best_checkpoint = checkpoint_dir / "best.ckpt"
        if rank_zero and (checkpoint_dir / "last.ckpt").exists():  # absent after no epoch (max_epochs 0)
            shutil.copyfile(checkpoint_dir / "last.ckpt", best_checkpoint)
    else:
        score = best.best_model_score
        best_checkpoint = Path(best.best_model_path or checkpoint_dir / "last.ckpt")
    kept_start = start_score is not None and not _beats(score, start_score, mode)
    if start_competes and rank_zero:
        # The chosen weights are best.ckpt, the file every later stage reads.
        if kept_start:
            best_checkpoint = (checkpoint_dir / START).replace(checkpoint_dir / "best.ckpt")
        else:
            (checkpoint_dir / START).unlink()
    return FitResult(
        best_checkpoint=best_checkpoint,
        run_id=run_id,
        resumed=resume_from is not None,
        seconds=time.perf_counter() - start,
        epochs=trainer.current_epoch,
        precision=trainer_config.precision,
        is_global_zero=trainer.is_global_zero,
        start_score=start_score,
        kept_start=kept_start,
    )


def _beats(score: torch.Tensor | None, start_score: float, mode: str) -> bool:
    """Whether a monitored ``score`` is strictly better than the start's (a tie keeps the start; a
    start without a finite score is beaten by any epoch that has one)."""
    if score is None or not torch.isfinite(score):
        return False
    if not np.isfinite(start_score):
        return True
    return float(score) > start_score if mode == "max" else float(score) < start_score
