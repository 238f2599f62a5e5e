"""`trainer.precision: auto`: bf16 autocast only where the machine runs it natively, and recorded."""

import json

import lightning as L
import pytest
import torch
from torch.utils.data import TensorDataset

from maskgd.training.run import FINGERPRINT, TrainerConfig, fit, native_bf16
from maskgd.training.segmentation import SegmentationDataModule, SegmenterLitModule

TINY = {"encoder": "vgg11", "width": 0.125, "decoder_channels": [8, 8, 16, 16]}


def cpu_with(monkeypatch, avx512_bf16: bool, amx: bool) -> None:
    monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: avx512_bf16, raising=False)
    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: amx, raising=False)


@pytest.mark.parametrize(
    ("avx512_bf16", "amx", "picked"),
    [(True, False, "bf16-mixed"), (False, True, "bf16-mixed"), (False, False, "32-true")],
)
def test_auto_picks_bf16_only_on_a_cpu_that_runs_it_natively(monkeypatch, avx512_bf16, amx, picked):
    cpu_with(monkeypatch, avx512_bf16, amx)
    assert TrainerConfig(precision="auto").on_this_machine() == TrainerConfig(precision=picked)


@pytest.mark.parametrize(("variable", "cap", "native"), [
    ("ONEDNN_MAX_CPU_ISA", "AVX2", False), ("DNNL_MAX_CPU_ISA", "avx512_core", False),
    ("ONEDNN_MAX_CPU_ISA", "AVX512_CORE_BF16", True), ("ONEDNN_MAX_CPU_ISA", "ALL", True),
])  # fmt: skip
def test_onednn_capped_below_bf16_counts_as_without_native_bf16(monkeypatch, variable, cap, native):
    cpu_with(monkeypatch, avx512_bf16=True, amx=False)
    monkeypatch.delenv("ONEDNN_MAX_CPU_ISA", raising=False)
    monkeypatch.setenv(variable, cap)
    assert native_bf16("cpu") is native


def test_a_cpu_without_the_probes_counts_as_without_native_bf16(monkeypatch):
    monkeypatch.delattr(torch.cpu, "_is_avx512_bf16_supported", raising=False)
    monkeypatch.delattr(torch.cpu, "_is_amx_tile_supported", raising=False)
    assert not native_bf16("cpu")


@pytest.mark.parametrize("gpu_bf16", [True, False])
def test_auto_on_a_gpu_asks_the_gpu(monkeypatch, gpu_bf16):
    cpu_with(monkeypatch, avx512_bf16=not gpu_bf16, amx=False)  # the CPU must not decide for the GPU
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "is_bf16_supported", lambda *args, **kwargs: gpu_bf16)
    for accelerator in ("gpu", "cuda", "auto"):
        assert native_bf16(accelerator) is gpu_bf16
    assert not native_bf16("mps")


def test_an_explicit_precision_is_kept(monkeypatch):
    cpu_with(monkeypatch, avx512_bf16=False, amx=False)
    assert TrainerConfig(precision="bf16-mixed").on_this_machine().precision == "bf16-mixed"


def test_a_training_records_its_precision_and_resumes_only_in_it(prepared_root, tmp_path, monkeypatch):
    cpu_with(monkeypatch, avx512_bf16=False, amx=False)
    checkpoints = tmp_path / "checkpoints"

    def train(precision: str):
        return fit(
            SegmenterLitModule(model=TINY),
            SegmentationDataModule(prepared_root, batch_size=6),
            checkpoints,
            settings={"model": TINY},
            trainer_config=TrainerConfig(precision=precision),
            max_epochs=1,
            monitor="val/iou",
        )

    first = train("auto")
    assert first.precision == "32-true"
    assert json.loads((checkpoints / FINGERPRINT).read_text())["settings"]["precision"] == "32-true"
    assert train("32-true").resumed  # what auto resolved to is the same run
    assert not train("bf16-mixed").resumed


class DtypeRecorder(L.LightningModule):
    """A linear model that records the dtype its layer computes in, step by step."""

    def __init__(self) -> None:
        super().__init__()
        self.layer = torch.nn.Linear(4, 1)
        self.dtypes = {"train": set(), "val": set()}

    def _loss(self, batch, part: str) -> torch.Tensor:
        output = self.layer(batch[0])
        self.dtypes[part].add(output.dtype)
        return output.float().square().mean()

    def training_step(self, batch, batch_index):
        return self._loss(batch, "train")

    def validation_step(self, batch, batch_index):
        self.log("val/loss", self._loss(batch, "val"))

    def configure_optimizers(self):
        return torch.optim.SGD(self.parameters(), lr=0.01)


def test_a_mixed_precision_training_validates_in_float32_as_the_weights_are_served(tmp_path):
    views = TensorDataset(torch.randn(8, 4))
    module = DtypeRecorder()
    fit(
        module, L.LightningDataModule.from_datasets(train_dataset=views, val_dataset=views, batch_size=4),
        tmp_path, settings={}, trainer_config=TrainerConfig(precision="bf16-mixed"), max_epochs=1,
        monitor="val/loss", mode="min", start_competes=True,
    )  # fmt: skip
    assert module.dtypes == {"train": {torch.bfloat16}, "val": {torch.float32}}
