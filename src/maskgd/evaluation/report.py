"""What the evaluation writes for people and tools: the report laid out like the paper's tables, the
pictures of the best and worst test views, the DVC plot tables, and the metrics flattened for MLflow.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from maskgd.data.images import write_rgb
from maskgd.evaluation.scoring import ranked_examples
from maskgd.grasp import Grasp
from maskgd.overlays import draw_grasps, mask_overlay

# The Mask-GD paper's figures (accuracy in %), for the report.
PAPER = {
    "cornell": {"image_wise": {"rgb": 95.9, "rgd": 96.4}, "object_wise": {"rgb": 96.1, "rgd": 96.5}, "fps": 9.43},
    "jacquard": {"rgb": 97.1, "rgd": 97.6},
    "scene_change": {"traditional": (93.6, 89.4), "seg_grasp": (97.1, 96.8)},
    "peers": {"Chu et al. (RGD)": (96.0, 96.1, 8.33), "ROI-GD": (93.6, 93.5, 25.16)},
}


def _pct(value: float | None) -> str:
    return "-" if value is None else f"{100 * value:.1f}"


def _with_interval(block: dict, method: str) -> str:
    """``96.3 (92.5-98.8)``: the accuracy and its 95% interval, or ``-``."""
    if method not in block:
        return "-"
    interval = block.get("ci95", {}).get(method)
    return _pct(block[method]) + (f" ({_pct(interval[0])}-{_pct(interval[1])})" if interval else "")


# The rows of our tables: (key in a test's block, label).
METHODS = (
    ("maskgd", "**ours: Mask-GD (predicted masks)**"),
    ("maskgd_gt_mask", "ours: Mask-GD with true masks (upper bound)"),
    ("whole_image", "ours: whole-image detector"),
    ("heuristic", "baseline: principal-axis heuristic (predicted masks)"),
    ("heuristic_gt_mask", "baseline: principal-axis heuristic (true masks)"),
)
# The real frames add Mask-GD as a colour camera runs it: its segmenter given no depth.
REAL_FRAME_METHODS = (*METHODS, ("maskgd_without_depth", "ours: Mask-GD without depth (a colour camera)"))


def _ranking_note(detection: dict | None) -> list[str]:
    """How the detectors ranked their grasps (``metrics["detection"]``), as report lines."""
    if not detection:
        return []
    looks = "one look" if detection["turns"] == 1 else f"{detection['turns']} quarter-turn looks"
    check = detection["opening_check"]
    checked = (
        f"Mask-GD's grasps re-scored by the opening check against their mask (weight {check['weight']}, "
        f"finger margin {check['finger_margin']} px); the whole-image detector has no mask to check against."
        if check["weight"]
        else "no opening check."
    )
    return ["", f"Both detectors: {looks} a view; {checked}"]


# The rows of the per-family breakdown: the methods a change of table can move (the heuristic on
# true masks cannot; on predicted masks it follows the segmenter's IoU, which is there).
FAMILY_METHODS = tuple((key, label) for key, label in METHODS if key in {"maskgd", "maskgd_gt_mask", "whole_image"})


def _family_lines(metrics: dict) -> list[str]:
    """Table III taken apart by table family: each family's test scenes on their own tables and the same
    scenes on the held-out family, per method, and the segmenter's IoU on both."""
    before = metrics.get("pooled_test_by_family")
    if not before:
        return []
    after = metrics.get("background_shift_by_family", {})
    shifted = metrics.get("background_shift", {}).get("family")
    lines = [
        "By table family: the test scenes drawn on each training family, on their own tables"
        + (f" and the same scenes on `{shifted}` (drop: the difference)." if after else "."),
        "",
        f"| family (images) | method | own tables | {f'on `{shifted}`' if after else '-'} | drop |",
        "|---|---|---|---|---|",
    ]
    for family, block in before.items():
        moved = after.get(family, {})
        own_iou, new_iou = block["segmentation_iou"], moved.get("segmentation_iou")
        lines.append(
            f"| {family} ({block['images']}) | segmentation IoU | {own_iou:.3f} | "
            + ("- | - |" if new_iou is None else f"{new_iou:.3f} | {own_iou - new_iou:.3f} |")
        )
        for key, label in FAMILY_METHODS:
            drop = f"{100 * (block[key] - moved[key]):.1f}" if key in moved else "-"
            lines.append(f"| | {label} | {_with_interval(block, key)} | {_with_interval(moved, key)} | {drop} |")
    return [*lines, ""]


def _real_frame_lines(name: str, real: dict) -> list[str]:
    """One set of real frames, zero-shot (a block of ``metrics["real_frames"]``), as report lines: the
    rows it has, and what its masks show (their IoU, or without true masks their share of the view)."""
    if "skipped" in real:
        return [f"Real frames `{name}`: skipped ({real['skipped']}).", ""]
    role = f", the {real['role']} objects' frames of `{real['object_grouping']}`" if "role" in real else ""
    masks = (
        f"Segmentation IoU {real['segmentation_iou']:.3f}."
        if real.get("segmentation_iou") is not None
        else "No true masks: no true-mask rows, no segmentation IoU."
    )
    skipped = len(real.get("frames_skipped", []))
    return [
        f"## Real frames, zero-shot: `{name}`",
        "",
        f"{real['images']} real frames of {real['objects']} objects (`{real['path']}`{role}), none trained on,",
        f"each framed by its centred {real['crop']}-pixel square. {masks} The predicted masks cover",
        f"{_pct(real['mask_area_fraction'])}% of the view on average."
        + (f" Frames that could not be used: {skipped} (`frames_skipped`)." if skipped else ""),
        "",
        "| method | top-1 accuracy |",
        "|---|---|",
        *(f"| {label} | {_with_interval(real, key)} |" for key, label in REAL_FRAME_METHODS if key in real),
        "",
    ]


def render_report(metrics: dict, dataset: str, input_kind: str) -> str:
    """Markdown laid out like the paper's Tables I to III, with the paper's figures beside ours and
    every accuracy of ours with its 95% interval over objects (scenes for multi-object)."""
    iw, ow = metrics.get("image_wise", {}), metrics.get("object_wise", {})
    paper_iw, paper_ow = PAPER["cornell"]["image_wise"], PAPER["cornell"]["object_wise"]
    fps = f"{metrics.get('fps', 0):.1f} (CPU)"
    lines = [
        f"# Evaluation on `{dataset}` ({input_kind.upper()} input)",
        "",
        "Top-1 rectangle metric (angle within 30 degrees, Jaccard above 0.25), accuracy in %, with the 95%",
        "interval in brackets: Wilson's, on the effective count of objects (the views of one object succeed",
        "or fail together; scenes for the multi-object test). Differences between methods, and the drop under",
        "the background shift, have paired intervals in `metrics/evaluate.json` (`differences`, `drop`). The paper's",
        "figures are for the real Cornell and Jacquard datasets on a GPU; ours are for the data and profile named",
        "above. The heuristic puts a fixed rectangle at the mask's centroid, closing across its minor principal",
        "axis: a figure it matches says little.",
        *_ranking_note(metrics.get("detection")),
        "",
        "## Table I: image-wise and object-wise accuracy",
        "",
        f"Test images: {iw.get('images', 0)} image-wise, {ow.get('images', 0)} object-wise"
        + (f" ({ow['objects']} objects)." if "objects" in ow else "."),
        "",
        "| method | image-wise | object-wise | FPS |",
        "|---|---|---|---|",
    ]
    lines += [
        f"| {label} | {_with_interval(iw, key)} | {_with_interval(ow, key)} | {fps if key == 'maskgd' else '-'} |"
        for key, label in METHODS
    ]
    lines += [
        f"| paper: Mask-GD, Cornell RGB | {paper_iw['rgb']} | {paper_ow['rgb']} | {PAPER['cornell']['fps']} (GPU) |",
        f"| paper: Mask-GD, Cornell RGD | {paper_iw['rgd']} | {paper_ow['rgd']} | - |",
    ]
    lines += [f"| paper: {name} | {a} | {b} | {peer_fps} |" for name, (a, b, peer_fps) in PAPER["peers"].items()]
    lines += [
        "",
        "Stricter readings of the metric: angle within 15 degrees (Jaccard above 0.25), and Jaccard above 0.4",
        "(angle within 30 degrees).",
        "",
        "| method | image-wise | angle < 15 | Jaccard > 0.4 | object-wise | angle < 15 | Jaccard > 0.4 |",
        "|---|---|---|---|---|---|---|",
    ]
    for key, label in METHODS:
        cells = []
        for block in (iw, ow):
            strict = block.get("strict", {})
            cells += [_pct(block.get(key)), _pct(strict.get("angle15", {}).get(key))]
            cells.append(_pct(strict.get("jaccard40", {}).get(key)))
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "## Table II: Jacquard (paper)",
        "",
        "| input | paper |",
        "|---|---|",
        f"| RGB | {PAPER['jacquard']['rgb']} |",
        f"| RGD | {PAPER['jacquard']['rgd']} |",
        "",
    ]
    shift, pooled = metrics.get("background_shift"), metrics.get("pooled_test", {})
    if shift:
        lines += [
            "## Table III: change of background",
            "",
            "The same test scenes before (both tests pooled) and after the background changes (ours: the test",
            f"scenes on `{shift.get('family', '?')}` tables, a family no training or validation view was drawn from,",
            f"{shift.get('images', 0)} images; trained on: {', '.join(metrics.get('training_families', [])) or '?'};",
            "the paper: trained on Jacquard, tested on Cornell). Mask-GD with true masks shows how much of a drop is",
            "the segmenter's.",
            "",
            "| method | before | after | drop |",
            "|---|---|---|---|",
        ]
        for key, label in METHODS:
            start, after = pooled.get(key), shift.get(key)
            drop = "-" if start is None or after is None else f"{100 * (start - after):.1f}"
            lines.append(f"| {label} | {_with_interval(pooled, key)} | {_with_interval(shift, key)} | {drop} |")
        (t_before, t_after), (s_before, s_after) = (
            PAPER["scene_change"]["traditional"],
            PAPER["scene_change"]["seg_grasp"],
        )
        lines += [
            f"| paper: traditional detector | {t_before} | {t_after} | {t_before - t_after:.1f} |",
            f"| paper: Seg + Grasp | {s_before} | {s_after} | {s_before - s_after:.1f} |",
            "",
        ]
    lines += [
        f"Segmentation IoU of the predicted masks on the test views: {metrics.get('segmentation_iou', 0):.3f}"
        + (
            f"; on the background-shift views: {metrics['segmentation_iou_background_shift']:.3f}."
            if "segmentation_iou_background_shift" in metrics
            else "."
        ),
        "",
    ]
    lines += _family_lines(metrics)
    for name, real in metrics.get("real_frames", {}).items():
        lines += _real_frame_lines(name, real)
    if "multi_object" in metrics:
        multi = metrics["multi_object"]
        lines += [
            "## Choosing the target among several objects",
            "",
            f"Multi-object scenes of the test objects, each object named in turn by a pixel on it "
            f"({multi['targets']} targets): top-1 accuracy against that object's own grasps.",
            "",
            "| method | per-target accuracy |",
            "|---|---|",
            f"| ours: Mask-GD (the object's mask component, whitened alone) | {_with_interval(multi, 'maskgd')} |",
            "| ours: whole-image detector told the target (its best detection centred on the object) | "
            f"{_with_interval(multi, 'whole_image_on_target')} |",
            f"| ours: whole-image detector, not told the target | {_with_interval(multi, 'whole_image')} |",
            "",
        ]
    lines += [
        f"Latency per image at batch 1 (CPU): segmentation {metrics.get('latency_ms', {}).get('segment', 0):.1f} ms, "
        f"detection {metrics.get('latency_ms', {}).get('detect', 0):.1f} ms.",
        "",
    ]
    return "\n".join(lines)


def overlay_examples(kind: str, part: dict[str, list], predictions: list[Grasp | None], count: int) -> dict:
    """The ``count`` best and worst views of a test part by Mask-GD's top-1 (``predictions``), as
    pictures named ``<kind>_<best|worst>_<rank>_<key>.png``: both masks' outlines, the labelled
    grasps dimmed, the top-1 drawn thick."""
    best, worst = ranked_examples(predictions, part["truths"], count)
    pictures: dict[str, np.ndarray] = {}
    for label, indices in (("best", best), ("worst", worst)):
        for rank, i in enumerate(indices):
            picture = mask_overlay(part["images"][i], part["true_masks"][i], part["predicted_masks"][i])
            picture = draw_grasps(
                draw_grasps(picture, part["truths"][i], dim=True),
                [predictions[i]] if predictions[i] else [],
                thickness=2,
            )
            pictures[f"{kind}_{label}_{rank}_{part['records'][i].key}.png"] = picture
    return pictures


def write_overlays(folder: Path, pictures: dict[str, np.ndarray]) -> None:
    """``pictures`` into ``folder``, in place of the pictures an earlier evaluation left there."""
    folder.mkdir(parents=True, exist_ok=True)
    for old in folder.glob("*.png"):
        old.unlink()
    for file_name, picture in pictures.items():
        write_rgb(folder / file_name, picture)


def write_plot_tables(folder: Path, sweeps: dict[str, dict], confusion: list[dict]) -> None:
    """The DVC plots: one CSV per threshold curve, a row per threshold and a column per test and model
    (``sweeps``: per test, per model, :func:`~maskgd.evaluation.scoring.threshold_sweeps`), and the
    angle confusion's (actual, predicted) rows."""
    folder.mkdir(exist_ok=True)
    first = next(iter(sweeps.values()))
    for curve in ("jaccard", "angle"):
        columns = [(kind, model) for kind, by_model in sweeps.items() for model in by_model]
        thresholds = [point["threshold"] for point in first["maskgd"][curve]]
        rows = ["threshold," + ",".join(f"{model}_{kind}" for kind, model in columns)] + [
            f"{threshold}," + ",".join(f"{sweeps[kind][model][curve][i]['accuracy']:.4f}" for kind, model in columns)
            for i, threshold in enumerate(thresholds)
        ]
        (folder / f"accuracy_vs_{curve}_threshold.csv").write_text("\n".join(rows) + "\n")
    (folder / "angle_confusion.csv").write_text(
        "actual,predicted\n" + "".join(f"{r['actual']},{r['predicted']}\n" for r in confusion)
    )


def flatten(tree: dict, prefix: str = "") -> dict[str, float]:
    """The numbers of a nested metrics block as MLflow metrics, named by their dotted path."""
    flat = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            flat |= flatten(value, f"{prefix}{key}.")
        elif isinstance(value, int | float):
            flat[f"{prefix}{key}"] = float(value)
    return flat
