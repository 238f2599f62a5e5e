"""The trained two-stage pipeline on a user's own images: :class:`Pipeline`.

A frame goes through the view the models trained on (the same fixed centre crop and resize; it is
never placed by labels), the segmenter finds the objects, and each object -- a connected component
of the mask -- is whitened on its own and handed to the detector, so that the robot can ask for a
grasp on one object among several. Grasps come back in the input frame's pixels. Objects outside
the view's crop are not seen.

An object larger in its view than the training views' objects (``ViewConfig.largest_object``) is
seen again in a wider square of the frame centred on it, so that the detector sees it at a scale it
learned (:func:`maskgd.segment.framed_again`); its mask stays the first view's.

A camera other than the training one is framed with ``crop``: the square of the frame that shows
what the training crop showed (the work area at the scale objects had in training), as a centred
side or ``(left, top, side)``; :func:`crop_for_scale` turns "my pixels per training pixel" into it.

A pipeline is loaded from the MLflow registry (``models:/maskgd@champion``, the bundle the evaluate
stage registers), from a saved bundle folder, or from the training stages' checkpoints.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import asdict, replace
from pathlib import Path

import cv2
import mlflow
import numpy as np
import torch
from mlflow.exceptions import MlflowException
from torch import nn

from maskgd.augment import Framing, ViewConfig, grasp_in_frame, view_image
from maskgd.masks import MIN_OBJECT_AREA, distances_to, nearest_to_centre, object_masks, whiten
from maskgd.models import to_tensor
from maskgd.models.detector import decode_detections
from maskgd.models.opening import OpeningCheck, OpeningCheckConfig
from maskgd.models.segmenter import Segmenter
from maskgd.models.turns import QuarterTurnEnsemble
from maskgd.prediction import DetectedObject, Prediction, ScoredGrasp
from maskgd.segment import framed_again, predict_masks, reads_without_depth
from maskgd.tracking import PIPELINE_RGB_ONLY, use_store
from maskgd.training.grasping import GraspLitModule
from maskgd.training.run import load_trained
from maskgd.training.segmentation import SegmenterLitModule

BUNDLE = "pipeline.json"
# "all", "central" (the object nearest the view's centre), "largest", an object's index, or a pixel
# (x, y) of the input image on the object.
Target = str | int | tuple[float, float]


class PipelineError(ValueError):
    """Input the pipeline cannot use, or a model it cannot find; the message says which."""


def parse_target(text: str | int | Sequence[float]) -> Target:
    """A target from the command line or a request: ``all``, ``central``, ``largest``, ``INDEX`` or ``x,y``."""
    if isinstance(text, int) or (isinstance(text, Sequence) and not isinstance(text, str)):
        return text if isinstance(text, int) else (float(text[0]), float(text[1]))
    text = text.strip()
    if text in ("all", "central", "largest"):
        return text
    if text.isdigit():
        return int(text)
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise PipelineError(
            f"target {text!r}: expected all, central, largest, an object index, or a pixel x,y"
        ) from None
    return x, y


class WholeView(nn.Module):
    """A segmenter that finds one object, the whole view, and so whitens nothing: with the
    whole-image detector it makes the baseline a :class:`Pipeline` too."""

    def predict_masks(self, images: torch.Tensor) -> torch.Tensor:
        return torch.ones((images.shape[0], *images.shape[-2:]), dtype=torch.bool)


class Pipeline:
    """Segmenter + detector + the view geometry they were trained on.

    ``min_object_area``: mask components smaller than this (in view pixels) are noise, not objects.
    ``turns``: the detector looks at each object in this many quarter turns, and ``detect`` ranks
    its grasps by what the turns agree on (:class:`~maskgd.models.turns.QuarterTurnEnsemble`; 1:
    one look). ``opening``: each grasp then re-scored by how well its opening fits the object's
    mask (:class:`~maskgd.models.opening.OpeningCheck`; by default no check).
    """

    def __init__(
        self,
        segmenter: Segmenter,
        detector: nn.Module,
        view: ViewConfig,
        angle_bins: int,
        min_object_area: int = MIN_OBJECT_AREA,
        turns: int = 1,
        opening: OpeningCheckConfig | None = None,
    ) -> None:
        self.segmenter, self.detector = segmenter.eval(), detector.eval()
        self.view, self.angle_bins, self.min_object_area = view, angle_bins, min_object_area
        looks = QuarterTurnEnsemble(self.detector, turns, angle_bins)
        self.detect = OpeningCheck(looks, opening or OpeningCheckConfig(), angle_bins).eval()

    @property
    def turns(self) -> int:
        return self.detect.detector.turns

    @property
    def opening(self) -> OpeningCheckConfig:
        return self.detect.config

    @classmethod
    def whole_image(cls, detector: nn.Module, view: ViewConfig, angle_bins: int, turns: int = 1) -> Pipeline:
        """The whole-image detector as a pipeline: the view is its one object, nothing is whitened and no
        depth is read. The evaluation's baseline, and what the evaluate stage registers for cameras
        without depth (``maskgd-rgb-only``). Its one object fills the view, which is never framed again."""
        return cls(WholeView(), detector, replace(view, largest_object=None), angle_bins, turns=turns)

    def with_turns(self, turns: int) -> Pipeline:
        """The same models, looking ``turns`` quarter turns (more accurate or faster than as saved)."""
        return Pipeline(
            self.segmenter, self.detector, self.view, self.angle_bins, self.min_object_area, turns, self.opening
        )

    # Loading and saving.

    @classmethod
    def from_checkpoints(cls, segmenter: Path, detector: Path, **options) -> Pipeline:
        """From the training stages' checkpoints (``best.ckpt`` files or the folders holding them)."""
        grasping = load_trained(GraspLitModule, detector)
        if grasping.hparams.get("view") is None:
            raise PipelineError(f"{detector}: the checkpoint does not say which view it was trained on")
        view = ViewConfig.from_dict(grasping.hparams["view"])
        segmenting = load_trained(SegmenterLitModule, segmenter)
        return cls(segmenting.model, grasping.model, view, grasping.config.angle_bins, **options)

    @classmethod
    def from_registry(cls, uri: str = "models:/maskgd@champion", root: Path | None = None) -> Pipeline:
        """From the MLflow registry of the project at ``root`` (default: the current folder)."""
        root = Path.cwd() if root is None else Path(root)
        use_store(root)
        try:
            model = mlflow.pyfunc.load_model(uri)
        except (MlflowException, OSError) as error:
            raise PipelineError(f"{uri}: not found in the registry at {root / 'mlruns'} ({error})") from error
        try:
            return model.unwrap_python_model().pipeline
        except (MlflowException, AttributeError):
            raise PipelineError(f"{uri}: not a maskgd pipeline model (the evaluate stage registers those)") from None

    def save(self, out_dir: Path) -> Path:
        """Write the pipeline as a bundle folder (what the registered ``maskgd`` model carries)."""
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        # Whole modules (pickled, as the registered stage models are): the bundle needs no configs to rebuild them.
        torch.save(self.segmenter, out_dir / "segmenter.pt")
        torch.save(self.detector, out_dir / "detector.pt")
        settings = {
            "view": asdict(self.view),
            "angle_bins": self.angle_bins,
            "min_object_area": self.min_object_area,
            "turns": self.turns,
            "opening_check": asdict(self.opening),
        }
        (out_dir / BUNDLE).write_text(json.dumps(settings, indent=1) + "\n")
        return out_dir

    @classmethod
    def load(cls, bundle_dir: Path) -> Pipeline:
        bundle_dir = Path(bundle_dir)
        try:
            settings = json.loads((bundle_dir / BUNDLE).read_text())
            segmenter = torch.load(bundle_dir / "segmenter.pt", map_location="cpu", weights_only=False)
            detector = torch.load(bundle_dir / "detector.pt", map_location="cpu", weights_only=False)
        except (OSError, ValueError, RuntimeError, EOFError) as error:
            raise PipelineError(f"{bundle_dir}: not a readable pipeline bundle ({error})") from error
        try:
            view = ViewConfig.from_dict(settings["view"])
            # Bundles from before the quarter turns looked once, and from before the opening check had none.
            turns = settings.get("turns", 1)
            opening = OpeningCheckConfig(**settings.get("opening_check", {}))
            return cls(segmenter, detector, view, settings["angle_bins"], settings["min_object_area"], turns, opening)
        except (KeyError, TypeError, ValueError) as error:
            raise PipelineError(f"{bundle_dir / BUNDLE}: not the settings of a pipeline ({error!r})") from error

    # Prediction.

    @torch.no_grad()
    def predict(
        self,
        rgb: np.ndarray,
        depth: np.ndarray | None = None,
        target: Target = "all",
        top_k: int = 5,
        crop: Framing | None = None,
        colour_only: bool = False,
    ) -> Prediction:
        """Objects and grasps in an ``(H, W, 3)`` uint8 RGB image of any size (``depth`` in metres,
        the same size, needed for RGD models and for a segmenter that reads height, unless it was
        trained to read views without depth too); ``crop`` frames another camera (see the module).
        ``colour_only``: a colour camera's way, the objects found from the colours alone (for a
        height-reading segmenter, GrabCut on the view's middle; weaker than with depth)."""
        rgb = _check_image(rgb, depth, self.view)
        if depth is None and not (colour_only or reads_without_depth(self.segmenter)):
            raise PipelineError(
                "this segmenter reads height above the table: give the depth map too (a camera without depth: "
                f"the objects found by colour, --colour-only, or models:/{PIPELINE_RGB_ONLY}@champion)"
            )
        height, width = rgb.shape[:2]
        if isinstance(crop, int | np.integer) and crop > min(height, width):
            # Cut to the frame, the square would show objects at another scale than the one asked for.
            raise PipelineError(f"crop side {crop} is larger than the {width}x{height} frame")
        try:
            image, view_depth, (left, top, side) = view_image(rgb, depth, self.view, crop)
        except ValueError as error:
            raise PipelineError(str(error)) from None
        mask = predict_masks(self.segmenter, [image], [view_depth], colour_only=colour_only)[0]
        box = (left, top, side)
        view_masks = object_masks(mask, self.min_object_area)
        frame_masks = [_to_frame(m, (height, width), box) for m in view_masks]
        if target == "central" and view_masks:
            target = nearest_to_centre(view_masks)  # in the view, whose middle is the crop's
        chosen, note = _choose(target, frame_masks)
        # Each chosen object whitened in its view, or, where it is larger than the training objects,
        # in a wider view of it (the view's square of the frame beside it).
        inputs = []
        for i in chosen:
            again = framed_again(
                self.segmenter, rgb, depth, self.view, box, view_masks[i], colour_only, self.min_object_area
            )
            inputs.append((image, view_masks[i], box) if again is None else again)
        detections = self.detect([to_tensor(whiten(view, m)) for view, m, _ in inputs]) if inputs else []
        grasps = {
            i: tuple(
                ScoredGrasp(grasp_in_frame(g.grasp, square, self.view.size), g.score)
                for g in decode_detections(detection, self.angle_bins)[:top_k]
            )
            for i, (_, _, square), detection in zip(chosen, inputs, detections, strict=True)
        }
        objects = []
        for index, frame_mask in enumerate(frame_masks):
            ys, xs = np.nonzero(frame_mask)
            bbox = (int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1) if len(xs) else (0, 0, 0, 0)
            objects.append(
                DetectedObject(index, int(len(xs)), bbox, frame_mask, grasps.get(index, ()), index in grasps)
            )
        if not objects:
            note = "no object found"
        return Prediction(width, height, tuple(objects), note)


def parse_crop(text: str | int | Sequence[int] | None) -> Framing | None:
    """A framing from the command line or a request: ``SIDE`` or ``LEFT,TOP,SIDE`` (pixels)."""
    if text is None or text == "":
        return None
    if isinstance(text, int) or (isinstance(text, Sequence) and not isinstance(text, str)):
        values = [text] if isinstance(text, int) else list(text)
    else:
        try:
            values = [int(v) for v in str(text).split(",")]
        except ValueError:
            values = []
    if len(values) not in (1, 3) or any(int(v) != v for v in values):
        raise PipelineError(f"crop {text!r}: expected SIDE or LEFT,TOP,SIDE in whole pixels")
    return int(values[0]) if len(values) == 1 else tuple(int(v) for v in values)


def crop_for_scale(view: ViewConfig, scale: float) -> int:
    """The centred crop side for a camera that sees the table at ``scale`` of its pixels per pixel
    of the training camera (2.0: objects twice as large in pixels as in training)."""
    if not scale > 0:
        raise PipelineError(f"scale {scale}: must be positive")
    if view.crop is None:
        raise PipelineError("this model trained on each frame's largest centred square: frame with a crop, not a scale")
    return max(1, round(view.crop * scale))


def _check_image(rgb, depth, view: ViewConfig) -> np.ndarray:
    if not isinstance(rgb, np.ndarray) or rgb.ndim != 3 or rgb.shape[2] not in (3, 4):
        shape = getattr(rgb, "shape", None)
        raise PipelineError(f"expected an (H, W, 3) RGB image, got {type(rgb).__name__} of shape {shape}")
    if rgb.shape[0] == 0 or rgb.shape[1] == 0:
        raise PipelineError("the image is empty (0 pixels)")
    if rgb.dtype != np.uint8:
        raise PipelineError(f"expected 8-bit pixels, got {rgb.dtype}")
    if depth is not None:
        _check_depth(depth, rgb.shape[:2])
    if view.input == "rgd" and depth is None:
        raise PipelineError("this model reads RGD: give the depth map too")
    return np.ascontiguousarray(rgb[..., :3])


# A grasping camera sees its table from well under this: a depth map whose middle value is beyond it is
# in other units than metres (millimetres, most often), and would make every height absurd.
_FARTHEST_TABLE_M = 10.0


def _check_depth(depth, shape: tuple[int, int]) -> None:
    if not isinstance(depth, np.ndarray) or depth.ndim != 2:
        shape_given = getattr(depth, "shape", None)
        raise PipelineError(f"expected an (H, W) depth map, got {type(depth).__name__} of shape {shape_given}")
    if depth.shape != tuple(shape):
        raise PipelineError(f"the depth map is {depth.shape[1]}x{depth.shape[0]}, the image {shape[1]}x{shape[0]}")
    valid = depth[np.isfinite(depth) & (depth > 0)]
    if valid.size == 0:
        raise PipelineError("the depth map holds no depth (every value is zero, negative or not a number)")
    # The median beyond the bound, told by counting (sorting every pixel cost 3.5 ms a 640x480 frame):
    # more than half the values beyond it, or exactly half and the middle pair's mean beyond it.
    beyond = np.count_nonzero(valid > _FARTHEST_TABLE_M)
    if 2 * beyond > valid.size or (2 * beyond == valid.size and np.median(valid) > _FARTHEST_TABLE_M):
        raise PipelineError(
            f"the depth map's median is {np.median(valid):g}: depth is read in metres (millimetres: divide by 1000)"
        )


def _to_frame(view_mask: np.ndarray, shape: tuple[int, int], crop: tuple[int, int, int]) -> np.ndarray:
    """A view-sized mask placed back over the input frame."""
    left, top, side = crop
    frame = np.zeros(shape, dtype=bool)
    resized = cv2.resize(view_mask.astype(np.uint8), (side, side), interpolation=cv2.INTER_NEAREST)
    frame[top : top + side, left : left + side] = resized.astype(bool)
    return frame


def _choose(target: Target, masks: list[np.ndarray], pick_radius: float = 15.0) -> tuple[list[int], str]:
    """The indices of the target objects, and a note when the target matched none."""
    if not masks:
        return [], ""
    if target == "all":
        return list(range(len(masks))), ""
    if target == "largest":
        return [0], ""
    if isinstance(target, int):
        if not 0 <= target < len(masks):
            return [], f"no object {target}: found {len(masks)}"
        return [target], ""
    x, y = target
    height, width = masks[0].shape
    if 0 <= int(y) < height and 0 <= int(x) < width:
        for index, mask in enumerate(masks):
            if mask[int(y), int(x)]:
                return [index], ""
    # Off every mask: the nearest object, if a click this close was meant for it.
    distances = distances_to(masks, x, y)
    nearest = int(np.argmin(distances))
    if distances[nearest] <= pick_radius:
        return [nearest], ""
    return [], f"no object at ({x:g}, {y:g})"


def load_pipeline(model: str | Path, root: Path | None = None) -> Pipeline:
    """A pipeline from a registry URI (``models:/maskgd@champion``), a bundle folder, or a folder of
    the training stages' checkpoints (the project's ``models/``: ``segmenter/`` and ``grasp/``)."""
    if str(model).startswith(("models:/", "runs:/")):
        return Pipeline.from_registry(str(model), root)
    path = Path(model).expanduser()
    if (path / BUNDLE).is_file():
        return Pipeline.load(path)
    if (path / "segmenter").is_dir() and (path / "grasp").is_dir():
        return Pipeline.from_checkpoints(path / "segmenter", path / "grasp")
    raise PipelineError(
        f"{model}: not a registry URI (models:/NAME@ALIAS), a pipeline bundle ({BUNDLE}) or a folder with "
        "segmenter/ and grasp/ checkpoints"
    )
