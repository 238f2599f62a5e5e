"""Training-ready parts (train, val, test_*) on disk: what the augment stage writes and the models read.

A part is a folder with ``images/<key>.png`` (RGB or RGD), ``masks/<key>.png``, ``depth/<key>.tiff``
where there is depth, and ``index.json``: one record per view with its key, source sample, object
and grasps. Beside the parts, ``view.json`` says how the views were cut from the frames, so that the
trained models carry that geometry to a user's images.
"""

from __future__ import annotations

import json
import zlib
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from maskgd.augment import AugmentConfig, View, ViewConfig, augment, build_augmenter, make_view, object_size
from maskgd.data.images import read_depth, read_mask, read_rgb, write_depth, write_mask, write_rgb
from maskgd.data.sample import DatasetError, GraspDataset, Sample, SampleEntry
from maskgd.grasp import Grasp, as_array, from_array
from maskgd.parallel import map_in_processes

INDEX = "index.json"
VIEW = "view.json"


@dataclass(frozen=True)
class PreparedRecord:
    key: str
    sample_id: str
    object_id: str
    grasps: list[list[float]]
    mask_source: str
    has_depth: bool

    @property
    def grasp_list(self) -> list[Grasp]:
        return from_array(np.asarray(self.grasps, dtype=np.float64))


def write_view(
    part_dir: Path, key: str, view: View, sample_id: str, object_id: str, mask_source: str
) -> PreparedRecord:
    """Write one view's files; the caller collects the records into :func:`write_index`."""
    write_rgb(part_dir / "images" / f"{key}.png", view.image)
    write_mask(part_dir / "masks" / f"{key}.png", view.mask)
    if view.depth is not None:
        write_depth(part_dir / "depth" / f"{key}.tiff", view.depth)
    return PreparedRecord(
        key=key,
        sample_id=sample_id,
        object_id=object_id,
        grasps=np.round(as_array(view.grasps), 4).tolist(),
        mask_source=mask_source,
        has_depth=view.depth is not None,
    )


def write_index(part_dir: Path, records: list[PreparedRecord]) -> None:
    part_dir.mkdir(parents=True, exist_ok=True)
    (part_dir / INDEX).write_text(json.dumps([asdict(r) for r in records], indent=1) + "\n")


def write_view_config(prepared_dir: Path, config: ViewConfig) -> None:
    Path(prepared_dir).mkdir(parents=True, exist_ok=True)
    (Path(prepared_dir) / VIEW).write_text(json.dumps(asdict(config), indent=1) + "\n")


def read_view_config(prepared_dir: Path) -> ViewConfig:
    path = Path(prepared_dir) / VIEW
    if not path.exists():
        raise FileNotFoundError(f"{path}: no view geometry here; run the augment stage first")
    return ViewConfig.from_dict(json.loads(path.read_text()))


def read_index(part_dir: Path) -> list[PreparedRecord]:
    path = Path(part_dir) / INDEX
    if not path.exists():
        raise FileNotFoundError(f"{path}: no prepared part here; run the augment stage first")
    return [PreparedRecord(**record) for record in json.loads(path.read_text())]


def object_size_quantile(part_dir: Path, quantile: float) -> float | None:
    """The ``quantile`` of the objects' sizes (:func:`~maskgd.augment.object_size`) in a prepared part's
    views, to 2 decimals (None: no view has an object)."""
    part_dir = Path(part_dir)
    sizes = [object_size(read_mask(part_dir / "masks" / f"{r.key}.png")) for r in read_index(part_dir)]
    sizes = [size for size in sizes if size > 0]
    return round(float(np.quantile(sizes, quantile)), 2) if sizes else None


def read_view(part_dir: Path, record: PreparedRecord) -> View:
    part_dir = Path(part_dir)
    depth = read_depth(part_dir / "depth" / f"{record.key}.tiff") if record.has_depth else None
    return View(
        image=read_rgb(part_dir / "images" / f"{record.key}.png"),
        depth=depth,
        mask=read_mask(part_dir / "masks" / f"{record.key}.png"),
        grasps=record.grasp_list,
    )


@dataclass(frozen=True)
class MaskChoice:
    """Which mask a part uses: the labelling stage's (``labels_dir``, with each sample's source), or,
    with ``prefer_shipped``, the dataset's own mask where it has one (the truth, for test parts)."""

    labels_dir: Path | None
    sources: dict[str, str]
    prefer_shipped: bool = False

    def pick(self, sample: Sample) -> tuple[np.ndarray, str]:
        if (self.prefer_shipped or self.labels_dir is None) and sample.mask is not None:
            return sample.mask, "shipped"
        if self.labels_dir is None:
            raise DatasetError(f"{sample.path}: no mask, and no labelled masks were given")
        return read_mask(self.labels_dir / f"{sample.sample_id}.png"), self.sources.get(sample.sample_id, "auto")


def _prepare_sample(
    load,
    entry: SampleEntry,
    masks: MaskChoice,
    view_config: ViewConfig,
    copies: int,
    augment_config: AugmentConfig | None,
    seed: int,
    part_dir: Path,
) -> list[PreparedRecord] | str:
    try:
        sample = load(entry)
        mask, source = masks.pick(sample)
        views = {entry.sample_id: make_view(sample.rgb, sample.depth, mask, sample.grasps, view_config)}
        if copies > 1:
            # Seeded per sample, so the output does not depend on how samples are shared among workers.
            augmenter = build_augmenter(augment_config, seed=zlib.crc32(f"{seed}:{entry.sample_id}".encode()))
            for copy in range(1, copies):
                rgb, depth, moved_mask, grasps = augment(augmenter, sample.rgb, sample.depth, mask, sample.grasps)
                views[f"{entry.sample_id}_a{copy}"] = make_view(rgb, depth, moved_mask, grasps, view_config)
    except DatasetError as error:
        return str(error)
    except ValueError as error:  # a sample the view cannot be made of, e.g. RGD without depth
        return f"{entry.rgb_path}: {error}"
    return [
        write_view(part_dir, key, view, entry.sample_id, entry.object_id, source)
        for key, view in views.items()
        if view.grasps  # a copy whose every grasp left the view teaches nothing
    ]


def prepare_part(
    dataset: GraspDataset,
    sample_ids: list[str],
    part_dir: Path,
    view_config: ViewConfig,
    masks: MaskChoice,
    copies: int = 1,
    augment_config: AugmentConfig | None = None,
    seed: int = 0,
    workers: int = 1,
) -> dict:
    """Write the views of ``sample_ids`` into ``part_dir``: one plain view per sample, plus
    ``copies - 1`` augmented ones. Returns counts, with the samples skipped and why."""
    if copies > 1 and augment_config is None:
        raise ValueError("augmented copies need an AugmentConfig")
    wanted = set(sample_ids)
    entries = [entry for entry in dataset.entries if entry.sample_id in wanted]
    missing = sorted(wanted - {entry.sample_id for entry in entries})
    arguments = [(dataset.load, e, masks, view_config, copies, augment_config, seed, part_dir) for e in entries]
    results = map_in_processes(_prepare_sample, arguments, workers, chunksize=4)
    records = [record for result in results if isinstance(result, list) for record in result]
    write_index(part_dir, records)
    skipped = {e.sample_id: r for e, r in zip(entries, results, strict=True) if isinstance(r, str)}
    skipped.update({sample_id: "not in the dataset (skipped by an earlier stage)" for sample_id in missing})
    written = sum(isinstance(result, list) for result in results)
    return {"samples": written, "views": len(records), "skipped": skipped}
