"""Datasets: the sample record, the readers, the synthetic generator and the download sources."""

from __future__ import annotations

from pathlib import Path

from maskgd.data.cornell import read_cornell
from maskgd.data.frames import read_frames
from maskgd.data.jacquard import read_jacquard
from maskgd.data.labelme import read_labelme_mask
from maskgd.data.sample import DatasetError, GraspDataset, Sample, SampleEntry, Skipped

READERS = {"cornell": read_cornell, "jacquard": read_jacquard, "frames": read_frames}


def read_dataset(root: Path, format: str, strict: bool = False) -> GraspDataset:
    """Index a dataset folder with the reader of its on-disk ``format`` (``cornell``, ``jacquard``, or
    ``frames``: your own, :mod:`maskgd.data.frames`)."""
    try:
        reader = READERS[format]
    except KeyError:
        raise ValueError(f"unknown dataset format {format!r}; known: {sorted(READERS)}") from None
    return reader(root, strict=strict)


__all__ = [
    "READERS",
    "DatasetError",
    "GraspDataset",
    "Sample",
    "SampleEntry",
    "Skipped",
    "read_cornell",
    "read_dataset",
    "read_frames",
    "read_jacquard",
    "read_labelme_mask",
]
