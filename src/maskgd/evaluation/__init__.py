"""Evaluation: the methods compared (one table, :class:`Methods`), the parts they are scored on,
scoring with intervals and stricter readings, the evaluate stage's tests, and what it writes (the
report laid out like the paper's tables, plot tables, pictures, MLflow metrics).

Modules, by concern: :mod:`~maskgd.evaluation.scoring`, :mod:`~maskgd.evaluation.methods`,
:mod:`~maskgd.evaluation.parts`, :mod:`~maskgd.evaluation.suite`, :mod:`~maskgd.evaluation.report`,
:mod:`~maskgd.evaluation.champions` (the registry's champions on a run's own test, for promotion);
what callers use is importable from here.
"""

from maskgd.evaluation.champions import champion_pipeline, score_champions, score_pipeline
from maskgd.evaluation.methods import (
    ROWS,
    Latency,
    MemoisedDetector,
    Methods,
    measure_latency,
    target_pixel,
    target_successes,
)
from maskgd.evaluation.parts import (
    RealFrameSet,
    load_part,
    load_real_frames,
    mask_area_fraction,
    predicted_part,
    read_part,
    real_frame_sets,
    view_ious,
    view_part,
)
from maskgd.evaluation.report import (
    METHODS,
    PAPER,
    flatten,
    overlay_examples,
    render_report,
    write_overlays,
    write_plot_tables,
)
from maskgd.evaluation.scoring import (
    ANGLE_THRESHOLDS,
    JACCARD_THRESHOLDS,
    STRICT,
    angle_confusion,
    ranked_examples,
    score_methods,
    scores_by_family,
    summarise,
    threshold_sweeps,
)
from maskgd.evaluation.suite import (
    ScoredTests,
    score_background_shift,
    score_multi_object,
    score_real_frames,
    score_test_parts,
)

__all__ = [
    "ANGLE_THRESHOLDS",
    "JACCARD_THRESHOLDS",
    "METHODS",
    "PAPER",
    "ROWS",
    "STRICT",
    "Latency",
    "MemoisedDetector",
    "Methods",
    "RealFrameSet",
    "ScoredTests",
    "angle_confusion",
    "champion_pipeline",
    "flatten",
    "load_part",
    "load_real_frames",
    "mask_area_fraction",
    "measure_latency",
    "overlay_examples",
    "predicted_part",
    "ranked_examples",
    "read_part",
    "real_frame_sets",
    "render_report",
    "score_background_shift",
    "score_champions",
    "score_methods",
    "score_multi_object",
    "score_pipeline",
    "score_real_frames",
    "score_test_parts",
    "scores_by_family",
    "summarise",
    "target_pixel",
    "target_successes",
    "threshold_sweeps",
    "view_ious",
    "view_part",
    "write_overlays",
    "write_plot_tables",
]
