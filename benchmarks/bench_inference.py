"""Latency of the whole two-stage pipeline at batch 1 (mask, whiten, detect), warm.

Default profile: the trained checkpoints in models/ on test views of the default data (run
`dvc repro` first). Paper profile: the same code path with the paper's model sizes (VGG16 U-Net++
at full width, ResNet-101 detector at 600 px), untrained weights, on the same views resized to 227.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2

from maskgd.data.prepared import read_index, read_view
from maskgd.evaluation import measure_latency
from maskgd.models.detector import DetectorConfig, build_detector
from maskgd.models.segmenter import HEIGHT_INPUTS, Segmenter, SegmenterConfig
from maskgd.training.grasping import GraspLitModule
from maskgd.training.run import load_trained
from maskgd.training.segmentation import SegmenterLitModule

from common import REPO, context


def describe(s: SegmenterConfig, d: DetectorConfig, view: int) -> str:
    """The trained models' sizes, as their checkpoints say."""
    inputs = " reading height" if s.inputs in HEIGHT_INPUTS else ""
    return (
        f"{view} px view, {s.encoder.upper()}x{s.width:g} U-Net++ @{s.input_size or view}{inputs}, "
        f"ResNet-{d.depth}x{d.width:g} @{d.image_size}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--root", type=Path, default=REPO, help="the checkout whose models/ and data/ to use")
    root = parser.parse_args().root
    part = root / "data/prepared/synthetic/test_image_wise"
    records = read_index(part)[:30]
    views = [read_view(part, r) for r in records]
    # The default segmenter reads height above the table: its time includes making it from depth.
    images, depths = [v.image for v in views], [v.depth for v in views]
    segmenter = load_trained(SegmenterLitModule, root / "models/segmenter").model
    grasp = load_trained(GraspLitModule, root / "models/grasp")
    detector = grasp.model
    default = measure_latency(segmenter, detector, images, depths)
    paper_segmenter = Segmenter(SegmenterConfig(encoder="vgg16", width=1.0, decoder_channels=(32, 64, 128, 256)))
    paper_detector = build_detector(DetectorConfig(depth=101, image_size=600, anchor_sizes=(128, 256, 512)))
    paper = measure_latency(paper_segmenter, paper_detector, [cv2.resize(i, (227, 227)) for i in images[:10]], warmup=2)
    results = {
        profile: {
            "segment_ms": round(latency.segment_ms, 1),
            "detect_ms": round(latency.detect_ms, 1),
            "total_ms": round(latency.total_ms, 1),
            "fps": round(latency.fps, 2),
        }
        for profile, latency in (
            (f"default ({describe(segmenter.config, grasp.config, images[0].shape[0])})", default),
            ("paper (227 px view, VGG16 U-Net++, ResNet-101 @600)", paper),
        )
    }
    print(json.dumps({"benchmark": "two-stage inference, batch 1", **context(), "results": results}, indent=2))


if __name__ == "__main__":
    main()
