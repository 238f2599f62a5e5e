"""One training stage again with some settings changed, on the data of a project whose default pipeline
has run: what a knob does, without re-running the pipeline.

``segmenter``: the segmenter trained as the train_segmenter stage trains it (same DataModule, same
LightningModule) with ``-S`` overrides of ``train_segmenter``; prints its mask IoU on the validation
views (and without their depth, for one trained on blank heights too: ``-S model.height_dropout=0.3``).
``grasp``: Mask-GD's detector trained as the train_grasp stage trains it (on views whitened
with their labelled masks, Lightning's validation on the segmenter's), with ``-S`` overrides of
``train_grasp`` (``model.sampled_rois=32`` for a model field, ``trainable.maskgd=heads`` for the
backbone frozen throughout); prints its top-1 accuracy on the
validation views whitened with their true masks, per shape too; ``--variant whole_image`` trains and
scores the whole-image detector instead, on the views as they are. ``--with-test`` adds what a choice
must not read (the project's reported figures): the test views (the segmenter's per table family), the
held-out family's views and, for the segmenter, each set of real frames of ``evaluate.real_frames``
(there also the masks' share of the view, all a set without true masks gives). ``--augment
key=value`` first re-makes the training views in a scratch folder with ``augment.augmentation``
changed, or ``augment.copies`` (the views each training image gives), the project's other data linked,
not copied. ``--world DIR`` scores the model on a world of another seed too
(``benchmarks/bench_turns.py`` makes one): 406 views of objects that are neither training nor test
objects, where a choice may look (the detector's top-1 on views whitened by their
true masks and, for Mask-GD's, by the project's segmenter's; the segmenter's mask IoU, and the project's
detector on the views whitened by its masks), view by view for ``compare_knobs.py``.
``--real-validation`` scores the detector on the validation objects' frames of each set of
``evaluate.real_frames`` with a grouping file (the frames kept apart from the reported ones), whitened
by the project's segmenter, each frame's hit listed so that two runs can be paired, the heuristic on
the same masks beside it; for ``segmenter``, Mask-GD there with the project's detector on the new
segmenter's masks (and without depth, where it reads views without depth). ``--crops 240 448`` frames
the world's views (re-made from its frames, the generator's masks their true masks) and those validation
frames at these crops too (``world@240``, ``<set>@240``): the objects larger or smaller in the view than
the models learned them, as another camera would show them. Both fit as the stage fits
(the same Trainer, checkpoints and float32 validation; a default run's model again, to the bit), log
nothing to MLflow and score the weights the stage keeps (its ``keep``: the last epoch or the best on
validation) in float32; ``--checkpoint best`` or ``last`` scores the other.

    python benchmarks/bench_knobs.py --project /tmp/run-a segmenter -S max_epochs=6 -S seed=1 --world /tmp/world1
    python benchmarks/bench_knobs.py --project /tmp/run-a grasp -S warmup_steps=200 --augment flip=true
    python benchmarks/bench_knobs.py --project /tmp/run-a grasp -S max_epochs=4 --world /tmp/world1
    python benchmarks/bench_knobs.py --project /tmp/run-a grasp -S appearance.hue=40 --real-validation
    python benchmarks/bench_knobs.py --project /tmp/run-a grasp --augment 'scale=[0.67,1.5]' --world /tmp/world1 \
        --real-validation --crops 240 448
"""

from __future__ import annotations

import argparse
import contextlib
import json
import subprocess
import sys
import tempfile
from dataclasses import asdict, replace
from pathlib import Path

import lightning as L
import numpy as np
import torch
import yaml

from maskgd.augment import AppearanceConfig, make_view
from maskgd.data import read_dataset
from maskgd.data.prepared import read_index, read_view_config
from maskgd.data.synthetic import SyntheticConfig, read_image_families
from maskgd.data.synthetic.objects import make_object
from maskgd.evaluation import (
    ROWS,
    Methods,
    load_real_frames,
    mask_area_fraction,
    predicted_part,
    read_part,
    real_frame_sets,
    view_ious,
    view_part,
)
from maskgd.masks import mean_mask_iou
from maskgd.metrics import image_successes
from maskgd.segment import reads_height, reads_without_depth
from maskgd.training.grasping import MONITOR as GRASP_MONITOR
from maskgd.training.grasping import GraspDataModule, GraspLitModule, training_epochs, variant_whitening
from maskgd.training.run import KEEP, FreezeFirstEpochs, TrainerConfig, fit, load_trained
from maskgd.training.segmentation import MONITOR as SEGMENTER_MONITOR
from maskgd.training.segmentation import SegmentationDataModule, SegmenterLitModule

from common import REPO, clone_env, context, right_by_shape

TEST_PARTS = ("test_image_wise", "test_object_wise")
# The views of another world (benchmarks/bench_turns.py makes one) that no training used.
WORLD_PARTS = ("val", *TEST_PARTS, "background_shift")


def parse_settings(pairs: list[str]) -> dict:
    """``key=value`` pairs, values read as YAML (``6``, ``true``, ``[0.9, 1.1]``); dotted keys nest."""
    settings: dict = {}
    for pair in pairs:
        key, _, value = pair.partition("=")
        *path, leaf = key.split(".")
        node = settings
        for part in path:
            node = node.setdefault(part, {})
        parsed = yaml.safe_load(value)
        if isinstance(parsed, str):  # YAML 1.1 reads 5e-4 (no dot) as a string
            try:
                parsed = float(parsed)
            except ValueError:
                pass
        node[leaf] = parsed
    return settings


def merged(base: dict, changes: dict) -> dict:
    out = dict(base)
    for key, value in changes.items():
        out[key] = merged(base.get(key, {}), value) if isinstance(value, dict) else value
    return out


def augment_changes(params: dict, augmentation: dict) -> dict:
    """``--augment``'s settings as changes of the ``augment`` section: a key of the section itself
    (``copies``) sets it, any other is one of ``augment.augmentation``."""
    section = {key: value for key, value in augmentation.items() if key in params["augment"] and key != "augmentation"}
    rest = {key: value for key, value in augmentation.items() if key not in section}
    return section | ({"augmentation": rest} if rest else {})


def remade_views(project: Path, params: dict, augmentation: dict, scratch: Path) -> Path:
    """A scratch project whose training views the augment stage re-made with ``augmentation``
    (:func:`augment_changes`)."""
    changed = merged(params, {"augment": augment_changes(params, augmentation)})
    (scratch / "params.yaml").write_text(yaml.safe_dump(changed, sort_keys=False))
    (scratch / "data").mkdir()
    for folder in ("raw", "masks", "splits", "segmented"):
        (scratch / "data" / folder).symlink_to((project / "data" / folder).resolve())
    script = REPO / "pipelines" / "augment.py"
    subprocess.run([sys.executable, str(script)], cwd=scratch, env=clone_env(REPO), check=True, capture_output=True)
    return scratch


def trained(
    module: L.LightningModule,
    data: L.LightningDataModule,
    params: dict,
    stage: dict,
    keep: str,
    scratch: Path,
    **fit_arguments,
) -> tuple[L.LightningModule, dict]:
    """``module`` fitted as its stage fits it (:func:`maskgd.training.run.fit`: the same Lightning
    Trainer, checkpointing and float32 validation), on one CPU in the precision the stages' ``trainer``
    settings give here and logging nothing; returned with the weights ``keep`` chooses (the ``best``
    epoch on validation or the ``last``), in float32 and eval mode, and the fit's figures (its seconds
    and the epoch kept, counted from 1)."""
    one_cpu = replace(TrainerConfig(**params["trainer"]), accelerator="cpu", devices=1, strategy="auto", num_nodes=1)
    with contextlib.redirect_stdout(sys.stderr):  # the validation lines; stdout is the JSON
        result = fit(
            module, data, scratch / "checkpoints", {}, one_cpu, stage["max_epochs"], keep=keep, **fit_arguments
        )
    kept = load_trained(type(module), result.best_checkpoint)
    epoch = torch.load(result.best_checkpoint, map_location="cpu", weights_only=False)["epoch"]
    return kept.float().eval(), {"fit_seconds": round(result.seconds, 1), "kept": keep, "epoch_kept": epoch + 1}


def segmenter_figures(
    project: Path,
    params: dict,
    stage: dict,
    prepared: Path,
    world: Path | None,
    with_test: bool,
    real_validation: bool,
    keep: str,
    scratch: Path,
    crops: tuple[int, ...] = (),
) -> dict:
    L.seed_everything(stage["seed"], workers=True)
    inputs = stage["model"].get("inputs", "rgb")
    module = SegmenterLitModule(model=stage["model"], lr=stage["lr"], weight_decay=stage["weight_decay"])
    data = SegmentationDataModule(
        prepared, stage["batch_size"], 0, AppearanceConfig(**stage["appearance"]), stage["seed"], inputs,
        stage["model"].get("height_dropout", 0.0),
    )  # fmt: skip
    freeze = FreezeFirstEpochs("model.encoder", stage["freeze_epochs"])
    module, figures = trained(
        module, data, params, stage, keep, scratch, monitor=SEGMENTER_MONITOR, callbacks=(freeze,)
    )
    network = module.model
    families = read_image_families(project / "data/raw" / params["dataset"])
    by_family: dict[str, list[float]] = {}
    for part in ("val", *TEST_PARTS, "background_shift") if with_test else ("val",):
        records, views = read_part(prepared / part)
        ious = view_ious(predicted_part(views, network))
        figures[part] = round(float(np.mean(ious)), 4)
        if part == "val" and reads_height(network) and reads_without_depth(network):
            blank = predicted_part([replace(v, depth=None) for v in views], network)
            figures["val_without_depth"] = round(float(np.mean(view_ious(blank))), 4)
        if part in TEST_PARTS:
            for record, iou in zip(records, ious, strict=True):
                by_family.setdefault(families[record.sample_id], []).append(iou)
    # Mask-GD with the project's detector (one look, no opening check) on this segmenter's masks.
    if world is not None or real_validation:
        detector = load_trained(GraspLitModule, project / "models/grasp").model.eval()
        methods = Methods(params["train_grasp"]["model"]["angle_bins"], maskgd=detector)
    if world is not None:
        world_params = read_world(world)[0]
        for suffix, parts in world_readings(world, crops, network):  # the masks predicted once, for both
            figures[f"world{suffix}"] = world_ious(parts)
            figures[f"world_predicted{suffix}"] = world_accuracy(methods, "maskgd", world_params, parts)
    if real_validation:
        rows = ("maskgd", "maskgd_without_depth", "heuristic")
        figures["real_validation"] = real_validation_hits(methods, rows, network, project, params, prepared, crops)
    if not with_test:
        return figures
    figures["test_by_family"] = {family: round(float(np.mean(v)), 4) for family, v in sorted(by_family.items())}
    # Per set of real frames: the masks' IoU (None without true masks) and their share of the view.
    for frames in real_frame_sets(params["evaluate"]["real_frames"], project):
        data = load_real_frames(frames, read_view_config(prepared), network)
        masks = data["predicted_masks"]
        figures.setdefault("real_frames", {})[frames.name] = {
            "mask_iou": mean_mask_iou(masks, data["true_masks"]) if "true_masks" in data else None,
            "mask_area_fraction": mask_area_fraction(masks),
        }
    return figures


def read_world(world: Path) -> tuple[dict, Path]:
    """The other world's params and its prepared views' folder."""
    params = yaml.safe_load((world / "params.yaml").read_text())
    return params, world / "data/prepared" / params["dataset"]


def read_parts(prepared: Path, names, segmenter=None) -> dict[str, tuple[list, dict]]:
    """Each named part's records and its views as a part to score (:func:`view_part`; with ``segmenter``'s
    masks predicted here)."""
    loaded = {}
    for name in names:
        records, views = read_part(prepared / name)
        loaded[name] = (records, view_part(views) if segmenter is None else predicted_part(views, segmenter))
    return loaded


def reframed_parts(world: Path, crop: int, segmenter=None) -> dict[str, tuple[list, dict]]:
    """The other world's parts as :func:`read_parts` gives them, each view re-made from its frame at
    ``crop`` (the held-out family's frames are the split stage's), with the generator's mask as its true
    mask."""
    params, prepared = read_world(world)
    name = params["dataset"]
    reader = params["datasets"][name]["format"]
    view = replace(read_view_config(prepared), crop=crop)
    loaded = {}
    for part in WORLD_PARTS:
        root = world / "data" / ("splits" if part == "background_shift" else "raw") / name
        frames = read_dataset(root / "background_shift" if part == "background_shift" else root, reader)
        records = read_index(prepared / part)
        samples = [frames.load(frames.entry(record.sample_id)) for record in records]
        views = [make_view(s.rgb, s.depth, s.mask, s.grasps, view) for s in samples]
        loaded[part] = (records, view_part(views) if segmenter is None else predicted_part(views, segmenter))
    return loaded


def world_readings(world: Path, crops: tuple[int, ...], segmenter=None):
    """The other world's parts as prepared (suffix ``""``), then framed at each of ``crops``
    (``"@<crop>"``), with ``segmenter``'s masks where given."""
    yield "", read_parts(read_world(world)[1], WORLD_PARTS, segmenter)
    for crop in crops:
        yield f"@{crop}", reframed_parts(world, crop, segmenter)


def world_ious(parts: dict[str, tuple[list, dict]]) -> dict:
    """The segmenter's mask IoU on each part of the other world (:func:`read_parts` with its masks), with
    each view's (its key, object and IoU, for ``compare_knobs.py`` to pair), and on all of them."""
    figures: dict = {}
    for part, (records, data) in parts.items():
        ious = view_ious(data)
        figures[part] = {
            "mean_iou": round(float(np.mean(ious)), 4),
            "views": len(records),
            "per_view": [[r.key, r.object_id, round(iou, 4)] for r, iou in zip(records, ious, strict=True)],
        }
    every = [row[2] for part in figures.values() for row in part["per_view"]]
    figures["all"] = {"mean_iou": round(float(np.mean(every)), 4), "views": len(every)}
    return figures


# Per detector (the train_grasp stage's variants): the row of the evaluation's method table that scores
# it on views with true masks, and the row on real frames.
VARIANTS = {"maskgd": ("maskgd_gt_mask", "maskgd"), "whole_image": ("whole_image", "whole_image")}


def grasp_figures(
    project: Path,
    params: dict,
    stage: dict,
    variant: str,
    prepared: Path,
    segmented: Path,
    world: Path | None,
    with_test: bool,
    real_validation: bool,
    keep: str,
    scratch: Path,
    crops: tuple[int, ...] = (),
) -> dict:
    L.seed_everything(stage["seed"], workers=True)
    bins = stage["model"]["angle_bins"]
    views_row, real_row = VARIANTS[variant]
    train_whitening, val_whitening = variant_whitening(variant, stage["whiten_training_with"])
    appearance = AppearanceConfig(**stage.get("appearance", {}))
    data = GraspDataModule(
        prepared, segmented, train_whitening, val_whitening, bins, stage["batch_size"],
        appearance=appearance, seed=stage["seed"],
    )  # fmt: skip
    module = GraspLitModule.from_settings(stage, asdict(read_view_config(prepared)))
    # What trains, as the stage decides for a training from scratch (``none`` needs a parent: refused);
    # a clone older than the setting trains all of it.
    trainable = stage.get("trainable", {}).get(variant, "all")
    epochs, frozen = training_epochs(trainable, stage["max_epochs"], stage["freeze_epochs"], fine_tuning=False)
    freeze = FreezeFirstEpochs("model.backbone", frozen)
    module, figures = trained(
        module, data, params, stage | {"max_epochs": epochs}, keep, scratch, monitor=GRASP_MONITOR,
        callbacks=(freeze,), val_check_interval=stage["val_check_interval"],
    )  # fmt: skip
    detector = module.model
    methods = Methods(bins, **{ROWS[views_row][0]: detector})
    parts = ("val", *TEST_PARTS) if with_test else ("val",)
    figures |= views_accuracy(methods, views_row, params, read_parts(prepared, parts))
    # The project's segmenter whitens the world's views for Mask-GD's detector and the real frames.
    needs_segmenter = real_validation or (world is not None and variant == "maskgd")
    segmenter = load_trained(SegmenterLitModule, project / "models/segmenter").model.eval() if needs_segmenter else None
    if world is not None:
        # Mask-GD's detector on the views whitened by their true masks, and by the project's segmenter's.
        world_params = read_world(world)[0]
        for suffix, parts in world_readings(world, crops, segmenter if variant == "maskgd" else None):
            figures[f"world{suffix}"] = world_accuracy(methods, views_row, world_params, parts)
            if variant == "maskgd":
                figures[f"world_predicted{suffix}"] = world_accuracy(methods, real_row, world_params, parts)
    if real_validation:
        rows = (real_row, "heuristic")
        figures["real_validation"] = real_validation_hits(methods, rows, segmenter, project, params, prepared, crops)
    return figures


def validation_frames(
    project: Path, params: dict, prepared: Path, segmenter, crops: tuple[int, ...] = ()
) -> dict[str, dict]:
    """Per set of ``evaluate.real_frames`` with a grouping file, its validation objects' frames (those kept
    apart from the reported ones) as a part, framed as ``prepared``'s views and masked by ``segmenter``:
    by the set's own crop (its name) and by each of ``crops`` (``<name>@<crop>``)."""
    view = read_view_config(prepared)
    parts = {}
    for frames in real_frame_sets(params["evaluate"]["real_frames"], project):
        if frames.objects is None:
            continue
        frames = replace(frames, role="validation")
        parts[frames.name] = load_real_frames(frames, view, segmenter)
        for crop in crops:
            parts[f"{frames.name}@{crop}"] = load_real_frames(replace(frames, crop=crop), view, segmenter)
    return parts


def real_validation_hits(
    methods: Methods,
    rows: tuple[str, ...],
    segmenter,
    project: Path,
    params: dict,
    prepared: Path,
    crops: tuple[int, ...] = (),
) -> dict:
    """The hits of each of ``rows`` that the frames allow (Mask-GD: one look, no opening check), the
    heuristic's on ``segmenter``'s masks among them, on the validation objects' frames of each real set
    with a grouping file (at each of ``crops`` too), frame by frame for the first row."""
    methods = replace(methods, heuristic=params["evaluate"]["heuristic"])
    figures = {}
    for name, data in validation_frames(project, params, prepared, segmenter, crops).items():
        hits = {
            row: image_successes(methods.predict(row, data), data["truths"]) for row in rows if ROWS[row][1] in data
        }
        figures[name] = {
            **{row: int(np.sum(h)) for row, h in hits.items()},
            "frames": len(data["truths"]),
            "per_frame": [
                [frame, obj, bool(hit)]
                for frame, obj, hit in zip(data["sample_ids"], data["object_ids"], hits[rows[0]], strict=True)
            ],
        }
    return figures


def world_accuracy(methods: Methods, row: str, world_params: dict, parts: dict[str, tuple[list, dict]]) -> dict:
    """Row ``row``'s top-1 accuracy on each part of the other world (:func:`views_accuracy`) and on all
    of its views."""
    figures = views_accuracy(methods, row, world_params, parts)
    right, views = sum(f["right"] for f in figures.values()), sum(f["views"] for f in figures.values())
    return figures | {"all": {"accuracy": round(right / views, 4), "views": views}}


def views_accuracy(methods: Methods, row: str, params: dict, parts: dict[str, tuple[list, dict]]) -> dict:
    """Row ``row``'s top-1 accuracy on each of :func:`read_parts`' parts (Mask-GD's: views whitened with
    their true masks, or with the segmenter's), per shape and per view too."""
    config = SyntheticConfig(**params["datasets"][params["dataset"]]["synthetic"])
    figures = {}
    for part, (records, data) in parts.items():
        successes = image_successes(methods.predict(row, data), data["truths"])
        shapes = [make_object(config, int(r.object_id)).shape for r in records]
        figures[part] = {
            "accuracy": round(float(np.mean(successes)), 4),
            "right": int(np.sum(successes)),
            "views": len(records),
            "by_shape": right_by_shape(shapes, successes),
            "per_view": [[r.key, r.object_id, bool(hit)] for r, hit in zip(records, successes, strict=True)],
        }
    return figures


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--project", type=Path, required=True, help="a project where the default dvc repro has run")
    parser.add_argument("stage", choices=("segmenter", "grasp"))
    parser.add_argument("-S", dest="settings", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--augment", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument(
        "--world", type=Path, help="also score on this world's views (a bench_turns.py world of another seed)"
    )
    parser.add_argument(
        "--variant", choices=sorted(VARIANTS), default="maskgd", help="grasp: which detector (the stage's variants)"
    )
    parser.add_argument(
        "--real-validation", action="store_true", help="also score the real sets' validation objects' frames"
    )
    parser.add_argument(
        "--crops", type=int, nargs="+", default=[], metavar="PIXELS",
        help="also frame the world's views and the real validation frames at these crops",
    )  # fmt: skip
    parser.add_argument(
        "--checkpoint", choices=KEEP,
        help="score the best validation epoch's weights or the last epoch's (default: what the stage keeps)",
    )  # fmt: skip
    parser.add_argument(
        "--with-test", action="store_true", help="also score the test views and the real frames (reported figures)"
    )
    args = parser.parse_args()
    project = args.project.resolve()
    params = yaml.safe_load((project / "params.yaml").read_text())
    name = params["dataset"]
    key = "train_segmenter" if args.stage == "segmenter" else "train_grasp"
    changes, augmentation = parse_settings(args.settings), parse_settings(args.augment)
    stage = merged(params[key], changes)
    # The weights scored: those asked for, or those the stage keeps (the best in projects made before
    # the stages had the setting).
    keep = args.checkpoint or stage.get("keep", "best")
    with tempfile.TemporaryDirectory() as scratch:
        source = remade_views(project, params, augmentation, Path(scratch)) if augmentation else project
        prepared, segmented = source / "data/prepared" / name, project / "data/segmented" / name
        if args.stage == "segmenter":
            figures = segmenter_figures(
                project, params, stage, prepared, args.world, args.with_test, args.real_validation, keep, Path(scratch),
                tuple(args.crops),
            )  # fmt: skip
        else:
            figures = grasp_figures(
                project, params, stage, args.variant, prepared, segmented, args.world, args.with_test,
                args.real_validation, keep, Path(scratch), tuple(args.crops),
            )  # fmt: skip
    header = {"benchmark": f"{args.stage} with changed settings", **context(), "project": str(project)}
    if args.stage == "grasp":
        header["variant"] = args.variant
    changed = {key: changes, "augment": augment_changes(params, augmentation)}
    print(json.dumps(header | {"changed": changed, "figures": figures}, indent=1))


if __name__ == "__main__":
    main()
