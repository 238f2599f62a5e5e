"""The registered ``maskgd`` model: the whole pipeline as an MLflow pyfunc, image in, grasps out.

Served with ``mlflow models serve -m models:/maskgd@champion --env-manager local``, it answers
``POST /invocations`` with ``{"dataframe_records": [{"image": <base64 PNG or JPEG>, "target": "all",
"depth": <base64 TIFF, optional>, "crop": "SIDE" or "LEFT,TOP,SIDE", optional, "colour_only": true for a
colour camera, optional}]}`` (``crop`` frames a camera other than the training one, as ``maskgd predict
--crop``, and ``colour_only`` is ``--colour-only``); each row's answer is
:meth:`maskgd.prediction.Prediction.to_dict`, or ``{"error": ...}`` for a row that cannot be read (the
other rows are still answered).
"""

from __future__ import annotations

import base64
import tempfile
from pathlib import Path

import cv2
import mlflow
import numpy as np
import pandas as pd
from mlflow.models import ModelSignature
from mlflow.types import ColSpec, Schema

from maskgd.pipeline import Pipeline, PipelineError, parse_crop, parse_target

SIGNATURE = ModelSignature(
    inputs=Schema(
        [
            ColSpec("string", "image"),
            ColSpec("string", "target", required=False),
            ColSpec("string", "depth", required=False),
            ColSpec("string", "crop", required=False),
            ColSpec("boolean", "colour_only", required=False),  # a colour camera: see Pipeline.predict
        ]
    )
)
# What the served model imports; the project's own environment provides these under --env-manager local.
REQUIREMENTS = ["torch", "torchvision", "opencv-python-headless", "numpy", "pandas", "mlflow"]


def encode_image(rgb: np.ndarray) -> str:
    """An RGB image as the base64 PNG a request carries."""
    ok, data = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    if not ok:
        raise ValueError("could not encode the image as PNG")
    return base64.b64encode(data.tobytes()).decode("ascii")


def encode_depth(depth: np.ndarray) -> str:
    """A depth map in metres as the base64 float32 TIFF a request carries."""
    ok, data = cv2.imencode(".tiff", np.asarray(depth, np.float32))
    if not ok:
        raise ValueError("could not encode the depth map as TIFF")
    return base64.b64encode(data.tobytes()).decode("ascii")


def decode_image(text: str, what: str = "image") -> np.ndarray:
    """A base64 PNG/JPEG (``image``: RGB uint8) or single-channel TIFF (``depth``: float32)."""
    try:
        data = np.frombuffer(base64.b64decode(text, validate=True), dtype=np.uint8)
    except (ValueError, TypeError) as error:
        raise PipelineError(f"{what}: not base64 ({error})") from None
    decoded = cv2.imdecode(data, cv2.IMREAD_COLOR if what == "image" else cv2.IMREAD_UNCHANGED) if data.size else None
    if decoded is None:
        raise PipelineError(f"{what}: not a readable image file")
    if what == "image":
        return cv2.cvtColor(decoded, cv2.COLOR_BGR2RGB)
    if decoded.ndim != 2:
        raise PipelineError(f"{what}: a depth map has one channel, got shape {decoded.shape}")
    return decoded.astype(np.float32)


class MaskGDModel(mlflow.pyfunc.PythonModel):
    """The pyfunc wrapper around a saved :class:`Pipeline` bundle (the ``pipeline`` artifact)."""

    def load_context(self, context) -> None:
        self.pipeline = Pipeline.load(Path(context.artifacts["pipeline"]))

    def predict(self, context, model_input: pd.DataFrame, params: dict | None = None) -> list[dict]:
        answers = []
        for row in model_input.to_dict("records"):
            try:
                # A field some rows leave out comes back as NaN in the others' frame: only strings count.
                depth, crop = row.get("depth"), row.get("crop")
                prediction = self.pipeline.predict(
                    decode_image(row["image"]),
                    decode_image(depth, "depth") if isinstance(depth, str) and depth else None,
                    parse_target(row.get("target") or "all"),
                    crop=parse_crop(crop if isinstance(crop, str) else None),
                    colour_only=row.get("colour_only") is True or row.get("colour_only") is np.True_,
                )
                answers.append(prediction.to_dict())
            except PipelineError as error:
                answers.append({"error": str(error)})
        return answers


def log_pipeline_model(pipeline: Pipeline, registered_name: str | None = None):
    """Log ``pipeline`` as a pyfunc model to the active MLflow run (registering it as
    ``registered_name`` when given); returns MLflow's model info."""
    with tempfile.TemporaryDirectory() as scratch:
        bundle = pipeline.save(Path(scratch) / "pipeline")
        return mlflow.pyfunc.log_model(
            name="model",
            python_model=str(Path(__file__).with_name("served_model.py")),
            artifacts={"pipeline": str(bundle)},
            signature=SIGNATURE,
            # A request's shape for users of the served model (an empty white frame: no objects).
            input_example=pd.DataFrame([{"image": encode_image(np.full((64, 64, 3), 255, np.uint8)), "target": "all"}]),
            pip_requirements=REQUIREMENTS,
            registered_model_name=registered_name,
        )
