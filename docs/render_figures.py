"""The figures of README.md and docs/benchmarks.md that the committed metrics give, written from them.

Each generated block lies between two marker lines (``<!-- begin NAME ... -->``, ``<!-- end NAME -->``):
the README's results table, and in docs/benchmarks.md the committed run's targets, its validation
figures and its Table III by table family. Every figure of the project in them comes from
``metrics/*.json``; the paper's figures are the ones ``../shared/REFERENCE.md`` quotes from the paper.

    python docs/render_figures.py            # rewrite the blocks from metrics/
    python docs/render_figures.py --check    # exit 1 (and say which file) when a block is stale

``tests/test_docs.py`` runs the check, so a figure that the metrics no longer give fails the tests.
"""

from __future__ import annotations

import argparse
import json
import sys
import textwrap
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def begin(name: str) -> str:
    return f"<!-- begin {name}: written by `python docs/render_figures.py` from metrics/*.json; do not edit by hand -->"


def end(name: str) -> str:
    return f"<!-- end {name} -->"


# Rows of the project's run: (label, key in a metrics block).
METHODS = [
    ("**Mask-GD** (predicted masks)", "maskgd"),
    ("Mask-GD with true masks (upper bound)", "maskgd_gt_mask"),
    ("whole-image detector (same detector, no mask)", "whole_image"),
    ("principal-axis heuristic, predicted masks", "heuristic"),
    ("principal-axis heuristic, true masks", "heuristic_gt_mask"),
    ("Mask-GD without depth (objects found by colour, `--colour-only`)", "maskgd_without_depth"),
]
# The paper's figures (RGB input; REFERENCE.md section 1), by the column they stand beside.
PAPER = {
    "image_wise": "95.9 (Cornell)",
    "object_wise": "96.1 (Cornell)",
    "background_shift": "97.1 -> 96.8 (Jacquard -> Cornell)",
    "real_jacquard": "97.1 (Jacquard, trained on it)",
    "real_cornell": "95.9 (Cornell image-wise, trained on it)",
}
PAPER_WHOLE_IMAGE = {"background_shift": "93.6 -> 89.4 (Jacquard -> Cornell)"}
PAPER_FPS = 9.43
TRAINED_DETECTORS = [("Mask-GD's detector", "maskgd"), ("the whole-image detector", "whole_image")]


def pct(value: float) -> str:
    """A share as a percentage with one decimal (``1.0`` as ``100``)."""
    text = f"{100 * value:.1f}"
    return "100" if text == "100.0" else text


def with_interval(block: dict, method: str, bold: bool = False) -> str:
    """``95.0 (90.0-98.8)``: a method's accuracy in a metrics block with its 95% interval, or a dash."""
    if method not in block:
        return "-"
    figure = f"**{pct(block[method])}**" if bold else pct(block[method])
    low_high = block.get("ci95", {}).get(method)
    return f"{figure} ({pct(low_high[0])}-{pct(low_high[1])})" if low_high else figure


def with_difference(difference: list[float]) -> str:
    """``+38.8 (+27.5 to +50.0)``: a paired difference ``[difference, low, high]`` in points."""
    value, low, high = (100 * v for v in difference)
    return f"{value:+.1f} ({low:+.1f} to {high:+.1f})"


def real_frame_sets(metrics: dict) -> list[tuple[str, dict]]:
    """The sets of real frames the evaluate stage scored (``metrics["real_frames"]``, blocks by set
    name), as ``(name, block)`` with the name as the tables print it (``Jacquard``); a skipped set
    keeps its ``skipped`` reason."""
    return [(name.capitalize(), block) for name, block in metrics.get("real_frames", {}).items()]


def _count(block: dict, unit: str = "frames") -> str:
    count = f"{block.get('images', block.get('targets', '?'))} {unit}"
    for group in ("objects", "scenes"):
        if group in block:
            count += f", {block[group]} {group}"
    return count


def render_table(metrics: dict, segment: dict) -> str:
    """The table (markdown) and the lines under it, from ``metrics/evaluate.json`` and ``metrics/segment.json``."""
    # (kind, short name, column title, metrics block)
    image_wise, object_wise = metrics["image_wise"], metrics["object_wise"]
    columns: list[tuple[str, str, str, dict]] = [
        ("image_wise", "image-wise", f"synthetic test, image-wise ({_count(image_wise)})", image_wise),
        ("object_wise", "object-wise", f"synthetic test, object-wise ({_count(object_wise)})", object_wise),
    ]
    shift = metrics.get("background_shift")
    if shift:
        title = f"background shift: the same scenes on `{shift.get('family', '?')}` tables ({_count(shift)})"
        columns.append(("background_shift", "background shift", title, shift))
    skipped = []
    for name, block in real_frame_sets(metrics):
        if "skipped" in block:
            skipped.append(f"{name}: {block['skipped']}")
        else:
            title = f"real {name} frames, zero-shot ({_count(block)})"
            columns.append((f"real_{name.lower()}", f"the {name} frames", title, block))
    multi = metrics.get("multi_object")
    if multi:
        columns.append(("multi_object", "multi-object", f"multi-object scenes ({_count(multi, 'targets')})", multi))

    lines = [
        "| top-1 rectangle accuracy, % (95% interval) | " + " | ".join(title for _, _, title, _ in columns) + " |",
        "|---" * (len(columns) + 1) + "|",
    ]
    for label, method in METHODS:
        if not any(method in block for _, _, _, block in columns):
            continue  # a row this run has no figure for (a colour-only segmenter has no "without depth" row)
        cells = []
        for kind, _, _, block in columns:
            if kind == "multi_object" and method == "whole_image":
                told = with_interval(block, "whole_image_on_target")
                cells.append(f"{told} told the target; {with_interval(block, 'whole_image')} not")
            else:
                cells.append(with_interval(block, method, bold=method == "maskgd"))
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    ious = {
        "image_wise": segment.get("test_image_wise", {}).get("mean_iou"),
        "object_wise": segment.get("test_object_wise", {}).get("mean_iou"),
        "background_shift": metrics.get("segmentation_iou_background_shift"),
    }
    cells = []
    for kind, _, _, block in columns:
        iou = block.get("segmentation_iou") if kind.startswith("real_") else ious.get(kind)
        cells.append(f"{iou:.3f}" if iou is not None else "-")
    lines.append("| segmenter's mask IoU | " + " | ".join(cells) + " |")
    paper = [PAPER.get(kind, "-") for kind, _, _, _ in columns]
    lines.append("| paper: Mask-GD, RGB, on real data (GPU) | " + " | ".join(paper) + " |")
    paper = [PAPER_WHOLE_IMAGE.get(kind, "-") for kind, _, _, _ in columns]
    lines.append("| paper: a detector on the whole image | " + " | ".join(paper) + " |")

    units = sorted({block["interval_over"] for _, _, _, block in columns if "interval_over" in block})
    shift = metrics["background_shift"]
    notes = [
        f"Intervals: Wilson's 95%, on the effective count of {' or '.join(units)} (the views of one object "
        "succeed or fail together). Before the background shift, on their own tables, the same scenes give Mask-GD "
        + f"{with_interval(metrics['pooled_test'], 'maskgd')} and the whole-image detector "
        + f"{with_interval(metrics['pooled_test'], 'whole_image')}; the drop, paired scene by scene: Mask-GD "
        + f"{with_difference(shift['drop']['maskgd'])}, the whole-image detector "
        + f"{with_difference(shift['drop']['whole_image'])} points. Mask-GD minus the whole-image detector, "
        + "paired: "
        + ", ".join(
            f"{short} {with_difference(block['differences']['maskgd-whole_image'])}"
            for _, short, _, block in columns
            if "maskgd-whole_image" in block.get("differences", {})
        )
        + " points."
    ]
    latency = metrics.get("latency_ms")
    if latency and "fps" in metrics:
        notes.append(
            f"The whole pipeline runs at {metrics['fps']} images/s at batch 1 on the committed run's CPU "
            f"(segment {latency['segment']} ms + detect {latency['detect']} ms a view; the paper: "
            f"{PAPER_FPS} FPS on a GPU)."
        )
    notes += [
        f"The {name} frames have no true masks (no true-mask rows, no IoU); "
        + (
            f"the column holds the frames of the {block['role']} objects of `{block['object_grouping']}`; "
            if "role" in block
            else ""
        )
        + f"the predicted masks cover {pct(block['mask_area_fraction'])}% of the view on average."
        for name, block in real_frame_sets(metrics)
        if "true_masks" in block  # what a set without true masks says of them
    ]
    notes += [f"Real frames skipped: {reason}." for reason in skipped]
    return "\n".join([*lines, "", *(textwrap.fill(note, 110, break_on_hyphens=False) for note in notes)])


def _drop(metrics: dict, method: str) -> float:
    """Points a method loses from the pooled tests to the same scenes on the held-out tables."""
    return 100 * (metrics["pooled_test"][method] - metrics["background_shift"][method])


def render_targets(metrics: dict, segment: dict, mask_label: dict) -> str:
    """The targets the issues set, each with the committed run's figure and whether it is met."""
    rows: list[tuple[str, str, bool]] = []
    image_wise, object_wise = metrics["image_wise"], metrics["object_wise"]
    rows.append(
        ("Mask-GD >= 90% image-wise (issue 13)", with_interval(image_wise, "maskgd"), image_wise["maskgd"] >= 0.90)
    )
    rows.append(
        ("Mask-GD >= 90% object-wise (issue 13)", with_interval(object_wise, "maskgd"), object_wise["maskgd"] >= 0.90)
    )
    heuristic = image_wise["heuristic_gt_mask"]
    rows.append(("heuristic with true masks <= 60% image-wise (issue 13)", pct(heuristic), heuristic <= 0.60))
    if "background_shift" in metrics:
        iou = metrics["segmentation_iou_background_shift"]
        rows.append(("segmenter IoU on the held-out table family >= 0.90 (issue 12)", f"{iou:.3f}", iou >= 0.90))
        plain = metrics.get("pooled_test_by_family", {}).get("plain", {}).get("segmentation_iou")
        if plain is not None:
            rows.append(("segmenter IoU on plain test tables >= 0.95 (issue 12)", f"{plain:.3f}", plain >= 0.95))
        ours, theirs = _drop(metrics, "maskgd"), _drop(metrics, "whole_image")
        rows.append(("Mask-GD's drop under the background shift <= 5 points (issue 12)", f"{ours:.1f}", ours <= 5))
        rows.append(
            (
                "... and smaller than the whole-image detector's (issue 12)",
                f"{ours:.1f} against {theirs:.1f}",
                ours < theirs,
            )
        )
    for name, block in real_frame_sets(metrics):
        if "skipped" in block:
            continue
        iou = block.get("segmentation_iou")
        if iou is not None:
            rows.append((f"zero-shot {name} frames: mask IoU >= 0.75 (issue 12)", f"{iou:.3f}", iou >= 0.75))
        if name == "Jacquard":
            ours, heuristic = block["maskgd"], block["heuristic_gt_mask"]
            rows.append(
                (
                    "zero-shot Jacquard frames: Mask-GD >= 80%, above the heuristic on true masks (issue 27)",
                    f"{with_interval(block, 'maskgd')} against {pct(heuristic)}",
                    ours >= 0.80 and ours > heuristic,
                )
            )
        if name == "Cornell":
            ours, heuristic = block["maskgd"], block["heuristic"]
            rows.append(
                (
                    "zero-shot Cornell frames: Mask-GD >= 70%, 10 points above the heuristic on its masks (issue 27)",
                    f"{with_interval(block, 'maskgd')} against {pct(heuristic)}",
                    ours >= 0.70 and ours >= heuristic + 0.10,
                )
            )
        if "maskgd_without_depth" in block:
            ours, colour = block["maskgd"], block["maskgd_without_depth"]
            rows.append(
                (
                    f"zero-shot {name} frames without depth: within 10 points of Mask-GD with it (issue 27)",
                    f"{with_interval(block, 'maskgd_without_depth')} against {pct(ours)}",
                    ours - colour <= 0.10,
                )
            )
    if "fps" in metrics:
        rows.append(
            ("the whole pipeline at >= 10 images/s on a CPU", f"{metrics['fps']} images/s", metrics["fps"] >= 10)
        )
    if "mean_iou" in mask_label:
        iou = mask_label["mean_iou"]
        rows.append(
            (
                f"automatic masks: mean IoU >= 0.90 on the {mask_label['samples']} synthetic frames",
                f"{iou:.3f} ({mask_label['flagged']} flagged)",
                iou >= 0.90,
            )
        )
    lines = ["| target | committed run | |", "|---|---|---|"]
    lines += [f"| {target} | {figure} | {'**met**' if met else '**not met**'} |" for target, figure, met in rows]
    return "\n".join(lines)


def render_families(metrics: dict) -> str:
    """Table III by table family: each family's test scenes on their own tables, then on the held-out one."""
    own, shifted = metrics.get("pooled_test_by_family", {}), metrics.get("background_shift_by_family", {})
    family = metrics.get("background_shift", {}).get("family", "held-out")
    lines = [
        f"| family (test images) | Mask-GD: own tables -> `{family}` | true masks | whole-image detector "
        "| heuristic, true masks | segmenter IoU |",
        "|---|---|---|---|---|---|",
    ]
    rows = [(name, own[name], shifted.get(name, {})) for name in sorted(own)]
    if "pooled_test" in metrics and "background_shift" in metrics:
        pooled = metrics["pooled_test"] | {"segmentation_iou": metrics.get("segmentation_iou")}
        shift = metrics["background_shift"] | {"segmentation_iou": metrics.get("segmentation_iou_background_shift")}
        rows.append(("pooled", pooled, shift))
    for name, before, after in rows:

        def pair(method: str, interval: bool = False, before=before, after=after) -> str:
            show = with_interval if interval else lambda block, key: pct(block[key]) if key in block else "-"
            return f"{show(before, method)} -> {show(after, method)}"

        iou = f"{before.get('segmentation_iou', 0):.3f} -> {after.get('segmentation_iou', 0):.3f}"
        cells = [
            pair("maskgd", True),
            pair("maskgd_gt_mask"),
            pair("whole_image", True),
            pair("heuristic_gt_mask"),
            iou,
        ]
        lines.append(f"| {name} ({before['images']}) | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def render_training(metrics: dict[str, dict]) -> str:
    """What each training stage of the committed run reached on validation, in what precision and time."""
    segmenter = metrics.get("train_segmenter", {})
    detectors = [(name, metrics.get(f"train_grasp_{key}", {})) for name, key in TRAINED_DETECTORS]
    parts = []
    if segmenter:
        parts.append(
            f"the segmenter's IoU {segmenter['val_iou']:.3f} after {segmenter['epochs']} epochs "
            f"({segmenter['precision']}, `Trainer.fit` {segmenter['train_seconds']} s)"
        )
    for name, block in detectors:
        if block:
            missing = block.get("val_without_prediction", 0)
            parts.append(
                f"{name} {pct(block['val_accuracy'])}% of {block['val_images']} views"
                + (f" ({missing} without a credible grasp)" if missing else "")
                + f" after {block['epochs']} epochs ({block['precision']}, {block['train_seconds']} s)"
            )
    return "Validation: " + "; ".join(parts) + "." if parts else ""


def load_metrics(root: Path) -> dict[str, dict]:
    """Every ``metrics/*.json`` of the project at ``root``, by name."""
    return {path.stem: json.loads(path.read_text()) for path in sorted((Path(root) / "metrics").glob("*.json"))}


def blocks(metrics: dict[str, dict]) -> dict[str, dict[str, str]]:
    """What each file's generated blocks hold, by file and block name."""
    evaluate, segment, labels = metrics["evaluate"], metrics.get("segment", {}), metrics.get("mask_label", {})
    return {
        "README.md": {"results": render_table(evaluate, segment)},
        "docs/benchmarks.md": {
            "targets": render_targets(evaluate, segment, labels),
            "families": render_families(evaluate),
            "training": render_training(metrics),
        },
    }


def render(text: str, name: str, block: str) -> str:
    """``text`` with everything between the markers of block ``name`` replaced by ``block``."""
    first, last = begin(name), end(name)
    if text.count(first) != 1 or text.count(last) != 1 or text.index(first) > text.index(last):
        raise ValueError(f"the marker lines of block {name!r} must be there once each, in order:\n{first}\n{last}")
    head, rest = text.split(first)
    _, tail = rest.split(last)
    return f"{head}{first}\n{block}\n{last}{tail}"


def render_files(root: Path) -> dict[Path, tuple[str, str]]:
    """Each file with generated blocks: its text now and its text with the blocks written from metrics/."""
    root = Path(root)
    rendered = {}
    for name, file_blocks in blocks(load_metrics(root)).items():
        path = root / name
        if not path.is_file():
            continue
        text = wanted = path.read_text()
        for block_name, block in file_blocks.items():
            wanted = render(wanted, block_name, block)
        rendered[path] = (text, wanted)
    return rendered


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, default=REPO, help="the project (README.md, docs/ and metrics/)")
    parser.add_argument("--check", action="store_true", help="only say whether the generated blocks are current")
    args = parser.parse_args(argv)
    stale = 0
    for path, (text, wanted) in render_files(args.root).items():
        if wanted == text:
            continue
        if args.check:
            print(f"{path}: figures differ from metrics/; run python docs/render_figures.py")
            stale += 1
        else:
            path.write_text(wanted)
            print(f"{path}: figures rewritten from metrics/")
    return 1 if stale else 0


if __name__ == "__main__":
    sys.exit(main())
