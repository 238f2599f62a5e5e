"""Mask-GD: segmentation-based robotic grasp detection, as a reproducible pipeline.

``maskgd.Pipeline`` is the trained pipeline on your own images (see :mod:`maskgd.pipeline`).
"""

__version__ = "0.1.0"
__all__ = ["Pipeline"]


def __getattr__(name: str):
    # Lazily, so that `maskgd synthesize` and the data stages do not import Lightning and the models.
    if name == "Pipeline":
        from maskgd.pipeline import Pipeline

        return Pipeline
    raise AttributeError(f"module 'maskgd' has no attribute {name!r}")
