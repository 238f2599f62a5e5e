"""Mask-GD: segmentation-based robotic grasp detection, as a reproducible pipeline."""

__version__ = "0.1.0"
