"""The README's picture: what the trained pipeline does on a real frame and on a synthetic test frame.

Loads the project's trained models (its ``models/segmenter`` and ``models/grasp`` checkpoints, with
the quarter turns and the opening check its ``params.yaml`` evaluates them with), runs
:class:`maskgd.pipeline.Pipeline` on a real Jacquard frame (framed as the evaluate stage frames the
real frames) and on a synthetic object-wise test frame (an object no training view held), and draws
each view with the predicted object outline and the top-1 grasp (``maskgd.overlays``: jaws green,
opening red), captioned with whether the top-1 is right by the rectangle metric. Writes one JPEG.

    python docs/draw_picture.py                     # after `dvc repro`: docs/images/predictions.jpg
    python docs/draw_picture.py --project /tmp/run --jacquard-id 0_1a9fa4c2... --synthetic-id 0130

The frames are the first of each set unless named, so the picture is not chosen by its result.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np
import yaml

from maskgd.augment import crop_box
from maskgd.data import read_dataset
from maskgd.grasp import Grasp
from maskgd.metrics import rectangle_match
from maskgd.models.opening import OpeningCheckConfig
from maskgd.overlays import draw_prediction
from maskgd.pipeline import Pipeline
from maskgd.splits import Split

REPO = Path(__file__).resolve().parents[1]
JACQUARD = REPO.parent / "shared" / "realdata" / "jacquard_samples_SteveHao74_ggcnn_shahao" / "Jacquard_Samples"
OUT = REPO / "docs" / "images" / "predictions.jpg"
PANEL = 360  # pixels a side of each drawn view
CAPTION = 44  # pixels of caption strip under each view


@dataclass
class Frame:
    """One frame to draw: what it is, its images, its labelled grasps and the square the pipeline views."""

    title: str
    rgb: np.ndarray
    depth: np.ndarray | None
    grasps: list[Grasp]
    crop: int | None = None


def project_pipeline(project: Path) -> Pipeline:
    """The project's trained segmenter and Mask-GD detector, looking as its evaluate stage makes them look."""
    params = yaml.safe_load((project / "params.yaml").read_text())
    evaluate = params.get("evaluate", {})
    return Pipeline.from_checkpoints(
        project / "models" / "segmenter",
        project / "models" / "grasp",
        turns=evaluate.get("turns", 1),
        opening=OpeningCheckConfig(**evaluate.get("opening_check", {})),
    )


def synthetic_frame(project: Path, sample_id: str | None = None, dataset: str = "synthetic") -> Frame:
    """A frame of the project's object-wise test part (the first unless ``sample_id``), whole."""
    params = yaml.safe_load((project / "params.yaml").read_text())
    data = read_dataset(project / "data" / "raw" / dataset, params["datasets"][dataset]["format"])
    split = Split.read(project / "data" / "splits" / dataset / "split.json")
    sample_id = sample_id or split.test["object_wise"][0]
    sample = data[data.sample_ids.index(sample_id)]
    return Frame(f"synthetic test frame {sample_id}, an unseen object", sample.rgb, sample.depth, sample.grasps)


def real_frame(path: Path, sample_id: str | None = None, dataset_format: str = "jacquard", crop: int = 1024) -> Frame:
    """A real frame (the first unless ``sample_id``), framed by its centred ``crop`` square."""
    data = read_dataset(path, dataset_format)
    index = data.sample_ids.index(sample_id) if sample_id else 0
    sample = data[index]
    name = dataset_format.capitalize()
    return Frame(f"real {name} frame, zero-shot", sample.rgb, sample.depth, sample.grasps, crop)


def top1_only(prediction):
    """The prediction with each target object's grasps cut to the overall top-1 (or none)."""
    best = prediction.best
    objects = tuple(
        replace(o, grasps=(best,) if best is not None and best in o.grasps else ()) for o in prediction.objects
    )
    return replace(prediction, objects=objects)


def framed(rgb: np.ndarray, prediction, square: tuple[int, int, int], size: int = PANEL):
    """The frame's ``(left, top, side)`` square resized to ``size`` and the prediction carried into it."""
    left, top, side = square
    scale = size / side
    view = cv2.resize(rgb[top : top + side, left : left + side], (size, size), interpolation=cv2.INTER_AREA)

    def carry(mask: np.ndarray) -> np.ndarray:
        window = mask[top : top + side, left : left + side].astype(np.uint8)
        return cv2.resize(window, (size, size), interpolation=cv2.INTER_NEAREST).astype(bool)

    def move(scored):
        g = scored.grasp
        grasp = replace(g, x=(g.x - left) * scale, y=(g.y - top) * scale, w=g.w * scale, h=g.h * scale)
        return replace(scored, grasp=grasp)

    objects = tuple(replace(o, mask=carry(o.mask), grasps=tuple(move(g) for g in o.grasps)) for o in prediction.objects)
    return view, replace(prediction, objects=objects, width=size, height=size)


def verdict(prediction, truths: list[Grasp]) -> str:
    best = prediction.best
    if best is None:
        return "no grasp found"
    return "top-1 right" if rectangle_match(best.grasp, truths) else "top-1 wrong (rectangle metric)"


def panel(pipeline: Pipeline, frame: Frame, size: int = PANEL) -> np.ndarray:
    """One frame's view with its predicted outline and top-1 grasp, and a caption strip under it."""
    prediction = top1_only(pipeline.predict(frame.rgb, frame.depth, target="central", crop=frame.crop))
    square = crop_box(frame.rgb.shape[:2], pipeline.view.crop if frame.crop is None else frame.crop)
    view, carried = framed(frame.rgb, prediction, square, size)
    drawn = draw_prediction(view, carried)
    strip = np.full((CAPTION, size, 3), 255, np.uint8)
    for row, text in enumerate((frame.title, verdict(prediction, frame.grasps))):
        cv2.putText(strip, text, (6, 17 + 20 * row), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    return np.vstack([drawn, strip])


def figure(pipeline: Pipeline, frames: list[Frame], size: int = PANEL) -> np.ndarray:
    """The panels side by side, 4 white pixels between them."""
    panels = [panel(pipeline, frame, size) for frame in frames]
    gap = np.full((panels[0].shape[0], 4, 3), 255, np.uint8)
    row = [panels[0]]
    for drawn in panels[1:]:
        row += [gap, drawn]
    return np.hstack(row)


def write_jpeg(image: np.ndarray, out: Path, quality: int = 88) -> Path:
    out.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(out), cv2.cvtColor(image, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality]):
        raise OSError(f"{out}: could not be written")
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--project", type=Path, default=REPO, help="a project whose `dvc repro` has run")
    parser.add_argument("--jacquard", type=Path, default=JACQUARD, help="the Jacquard samples' folder")
    parser.add_argument("--jacquard-id", help="the real frame to draw (default: the first)")
    parser.add_argument("--crop", type=int, default=1024, help="the real frame's centred square (the evaluate stage's)")
    parser.add_argument("--synthetic-id", help="the object-wise test frame to draw (default: the first)")
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args(argv)
    pipeline = project_pipeline(args.project)
    frames = [
        real_frame(args.jacquard, args.jacquard_id, "jacquard", args.crop),
        synthetic_frame(args.project, args.synthetic_id),
    ]
    out = write_jpeg(figure(pipeline, frames), args.out)
    print(f"{out}: {out.stat().st_size / 1024:.0f} KB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
