"""The sample record every reader produces, and the dataset index that loads samples lazily."""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from maskgd.grasp import Grasp
from maskgd.parallel import map_in_processes


class DatasetError(ValueError):
    """A dataset file that cannot be used; the message names the file."""


@dataclass
class Sample:
    """One image of a grasp dataset with everything known about it.

    ``rgb`` is ``(H, W, 3)`` uint8 in RGB order; ``depth`` ``(H, W)`` float32 in metres; ``mask``
    ``(H, W)`` bool, True on the object; ``background`` the empty-scene RGB image where the dataset
    has one (Cornell's ``pcdb_`` images).
    """

    rgb: np.ndarray
    depth: np.ndarray | None
    mask: np.ndarray | None
    grasps: list[Grasp]
    negatives: list[Grasp]
    object_id: str
    path: Path
    sample_id: str
    background: np.ndarray | None = None


@dataclass(frozen=True)
class Skipped:
    """A file a reader passed over, and why."""

    path: Path
    reason: str


@dataclass
class SampleEntry:
    """What a reader learns about a sample without decoding its images: ids, labels and file paths."""

    sample_id: str
    object_id: str
    rgb_path: Path
    grasps: list[Grasp]
    negatives: list[Grasp] = field(default_factory=list)
    depth_path: Path | None = None
    mask_path: Path | None = None
    background_path: Path | None = None


@dataclass
class GraspDataset(Sequence[Sample]):
    """An indexed dataset: labels are parsed up front, images are decoded when a sample is read.

    ``skipped`` lists the samples left out and why; ``dropped_rectangles`` counts rectangles removed
    from otherwise usable label files (NaN coordinates, zero size); ``notes`` records fallbacks a
    user should know about (for example object ids taken from image ids).
    """

    format: str
    root: Path
    entries: list[SampleEntry]
    load: Callable[[SampleEntry], Sample]
    skipped: list[Skipped] = field(default_factory=list)
    dropped_rectangles: int = 0
    notes: list[str] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.entries)

    def skip(self, path: Path, error: DatasetError, strict: bool) -> None:
        """Record the sample at ``path`` as skipped for ``error``; with ``strict``, raise it instead."""
        if strict:
            raise error
        self.skipped.append(Skipped(path, str(error)))

    def __getitem__(self, index: int) -> Sample:  # type: ignore[override]
        return self.load(self.entries[index])

    def __iter__(self) -> Iterator[Sample]:
        return (self.load(entry) for entry in self.entries)

    @property
    def sample_ids(self) -> list[str]:
        return [entry.sample_id for entry in self.entries]

    def entry(self, sample_id: str) -> SampleEntry:
        for entry in self.entries:
            if entry.sample_id == sample_id:
                return entry
        raise KeyError(f"no sample {sample_id!r} in {self.root}")

    def verify(self, workers: int = 1) -> list[Skipped]:
        """Decode every sample (in ``workers`` processes); move the ones that fail to ``skipped`` and
        return them."""
        errors = map_in_processes(_decode_error, [(self.load, entry) for entry in self.entries], workers, chunksize=16)
        rejected = [Skipped(entry.rgb_path, error) for entry, error in zip(self.entries, errors, strict=True) if error]
        self.entries = [entry for entry, error in zip(self.entries, errors, strict=True) if error is None]
        self.skipped.extend(rejected)
        return rejected

    def summary(self) -> dict:
        """Counts for a manifest: samples, objects, rectangles, what was dropped and skipped."""
        return {
            "format": self.format,
            "samples": len(self.entries),
            "objects": len({entry.object_id for entry in self.entries}),
            "positive_rectangles": sum(len(entry.grasps) for entry in self.entries),
            "negative_rectangles": sum(len(entry.negatives) for entry in self.entries),
            "samples_with_depth": sum(entry.depth_path is not None for entry in self.entries),
            "samples_with_mask": sum(entry.mask_path is not None for entry in self.entries),
            "dropped_rectangles": self.dropped_rectangles,
            "skipped": [{"path": str(s.path), "reason": s.reason} for s in self.skipped],
            "notes": list(self.notes),
        }


def _decode_error(load: Callable[[SampleEntry], Sample], entry: SampleEntry) -> str | None:
    """Why ``entry`` cannot be loaded, or None where it can."""
    try:
        load(entry)
    except DatasetError as error:
        return str(error)
    return None
