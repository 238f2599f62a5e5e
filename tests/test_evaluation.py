"""The evaluation's pieces on cases whose answers are known: scoring with intervals, the stricter
readings, the threshold sweeps, the angle confusion, the heuristic baseline, the method table and the
multi-object target check."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
import torch

from maskgd.augment import View
from maskgd.baselines import principal_axis_grasp
from maskgd.data.cornell import read_cornell
from maskgd.data.images import read_rgb
from maskgd.data.synthetic import SyntheticConfig, fill, generate_multi_object, read_scene_objects
from maskgd.data.synthetic.objects import annulus
from maskgd.evaluation import (
    MemoisedDetector,
    Methods,
    angle_confusion,
    score_methods,
    scores_by_family,
    summarise,
    target_successes,
    threshold_sweeps,
    view_part,
)
from maskgd.grasp import Grasp, encode_angle
from maskgd.metrics import accuracy_interval, paired_difference
from maskgd.models import to_tensor
from maskgd.prediction import DetectedObject, Prediction, ScoredGrasp

TRUTHS = [[Grasp(50 + 10 * i, 60, 10.0 * i - 40, 30, 14)] for i in range(8)]


def shifted(grasp: Grasp, dx: float = 0.0, dtheta: float = 0.0) -> Grasp:
    return Grasp(grasp.x + dx, grasp.y, grasp.theta + dtheta, grasp.w, grasp.h)


def test_perfect_predictions_score_one_and_shifted_ones_zero():
    perfect = [truths[0] for truths in TRUTHS]
    moved = [shifted(t[0], dx=40) for t in TRUTHS]
    block = score_methods({"perfect": perfect, "moved": moved, "none": [None] * len(TRUTHS)}, TRUTHS)
    assert block["perfect"] == 1.0 and block["moved"] == 0.0 and block["none"] == 0.0
    # Wilson's interval for 8 of 8 and 0 of 8: never the point a bootstrap would collapse to.
    assert block["ci95"]["perfect"] == [0.6756, 1.0] and block["ci95"]["moved"] == [0.0, 0.3244]
    assert block["strict"]["angle15"]["perfect"] == block["strict"]["jaccard40"]["perfect"] == 1.0
    assert block["images"] == len(TRUTHS)


def test_scores_by_family_take_a_test_apart_and_skip_images_of_no_known_family():
    perfect = [truths[0] for truths in TRUTHS]
    moved = [shifted(t[0], dx=40) for t in TRUTHS]
    # The first three images are plain, the next four wood, the last of no known family.
    families = ["plain"] * 3 + ["wood"] * 4 + [None]
    mixed = perfect[:3] + moved[3:]
    ious = [0.9, 0.9, 0.9, 0.5, 0.5, 0.7, 0.7, 0.0]
    blocks = scores_by_family(families, {"mixed": mixed, "perfect": perfect}, TRUTHS, ious)
    assert list(blocks) == ["plain", "wood"]
    assert blocks["plain"]["mixed"] == 1.0 and blocks["wood"]["mixed"] == 0.0 and blocks["wood"]["perfect"] == 1.0
    assert (blocks["plain"]["images"], blocks["wood"]["images"]) == (3, 4)
    assert blocks["plain"]["segmentation_iou"] == 0.9 and blocks["wood"]["segmentation_iou"] == 0.6
    assert blocks["wood"]["ci95"]["mixed"] == [0.0, 0.4899]  # 0 of 4, Wilson
    with pytest.raises(ValueError, match="7 families"):
        scores_by_family(families[:7], {"mixed": mixed}, TRUTHS, ious)


def test_stricter_readings_fail_what_the_standard_metric_lets_pass():
    turned = [shifted(t[0], dtheta=20) for t in TRUTHS]  # within 30 degrees, not within 15
    thin = [Grasp(t[0].x, t[0].y, t[0].theta, t[0].w, t[0].h / 3) for t in TRUTHS]  # Jaccard 1/3
    block = score_methods({"turned": turned, "thin": thin}, TRUTHS)
    assert block["turned"] == 1.0 and block["strict"]["angle15"]["turned"] == 0.0
    assert block["strict"]["jaccard40"]["turned"] == 1.0
    assert block["thin"] == 1.0 and block["strict"]["jaccard40"]["thin"] == 0.0


def test_accuracy_interval_is_wilsons_and_stays_honest_at_the_ends():
    """Planted bug it catches: a percentile bootstrap, which reports 34 of 34 as 100.0 (100.0-100.0)."""
    # Wilson's interval for 32 of 40, as a textbook gives it: 0.652-0.895.
    low, high = accuracy_interval([True] * 32 + [False] * 8)
    assert (round(low, 3), round(high, 3)) == (0.652, 0.895)
    # All right: the lower bound is about the exact (Clopper-Pearson) one-sided 0.025 ** (1 / 34) = 0.897.
    low, high = accuracy_interval([True] * 34)
    assert round(low, 3) == 0.898 and high == 1.0
    low, high = accuracy_interval([False] * 34)
    assert low == 0.0 and round(high, 3) == 0.102
    assert accuracy_interval([]) == (0.0, 1.0)
    assert summarise({"m": [True] * 34})["ci95"]["m"] == [0.8985, 1.0]


def test_an_interval_over_objects_counts_objects_not_their_views():
    """Planted bug it catches: groups ignored (every view counted as independent evidence)."""
    rng = np.random.default_rng(0)
    # One view per object: counting objects is counting images.
    singles = rng.random(40) < 0.8
    assert accuracy_interval(singles, groups=[f"{i:03d}" for i in range(40)]) == accuracy_interval(singles)
    # Ten objects of five views each, whose views succeed or fail together: ten pieces of evidence, not
    # fifty, and the interval is about sqrt(5) times as wide as one over images would claim.
    objects = np.repeat(np.arange(10), 5)
    together = np.repeat(rng.random(10) < 0.7, 5)
    images_low, images_high = accuracy_interval(together)
    objects_low, objects_high = accuracy_interval(together, groups=objects)
    assert accuracy_interval(together[::5]) == pytest.approx((objects_low, objects_high))
    assert 1.8 < (objects_high - objects_low) / (images_high - images_low) < 2.4
    # All 34 right on 7 objects: 7 observations, not 34 (Wilson's lower bound for 7 of 7).
    low, _ = accuracy_interval([True] * 34, groups=[i % 7 for i in range(34)])
    assert round(low, 3) == round(7 / (7 + 1.959964**2), 3)
    block = score_methods({"m": [None] * 4}, TRUTHS[:4], groups=["a", "a", "b", "b"])
    assert block["interval_over"] == "objects" and score_methods({"m": [None]}, TRUTHS[:1])["interval_over"] == "images"
    assert summarise({"m": [True, False]}, groups=["s1", "s2"], unit="scenes")["interval_over"] == "scenes"
    with pytest.raises(ValueError, match="3 group labels for 4"):
        accuracy_interval([True] * 4, groups=["a", "b", "c"])


def test_a_paired_difference_cancels_what_both_methods_share():
    """Planted bug it catches: the two methods resampled apart, as two separate intervals would be."""
    rng = np.random.default_rng(0)
    # The second method is the first with 4 of 80 views lost: a difference of 5 points that two
    # separate intervals (each about +-9 points wide) could not show; the paired one excludes zero.
    first = rng.random(80) < 0.6
    second = first.copy()
    second[np.flatnonzero(first)[:4]] = False
    difference, low, high = paired_difference(first, second, seed=0)
    assert difference == pytest.approx(0.05) and 0 < low < difference < high <= 0.1
    assert paired_difference(first, second, seed=0) == (difference, low, high)
    separate = accuracy_interval(first)
    assert separate[1] - separate[0] > 2 * (high - low)
    block = summarise({"maskgd": first, "whole_image": second, "heuristic": first})
    assert block["differences"]["maskgd-whole_image"] == [round(v, 4) for v in (difference, low, high)]
    assert block["differences"]["maskgd-heuristic"] == [0.0, 0.0, 0.0]
    assert "maskgd_gt_mask-heuristic_gt_mask" not in block["differences"]
    with pytest.raises(ValueError, match="same images"):
        paired_difference([True], [True, False])


class CountingDetector(torch.nn.Module):
    """Answers each image with its own mean, counting the images it was shown."""

    def __init__(self):
        super().__init__()
        self.shown = 0

    def forward(self, images):
        self.shown += len(images)
        return [{"scores": image.mean().reshape(1)} for image in images]


def test_a_memoised_detector_answers_a_repeated_image_from_memory():
    detector = CountingDetector()
    memoised = MemoisedDetector(detector)
    first, second = torch.zeros(3, 8, 8), torch.ones(3, 8, 8)
    answers = memoised([first, second, first.clone()])
    assert detector.shown == 2 and [float(a["scores"]) for a in answers] == [0.0, 1.0, 0.0]
    assert [float(a["scores"]) for a in memoised([second, first])] == [1.0, 0.0] and detector.shown == 2
    # Same bytes, another shape: another image.
    memoised([torch.zeros(3, 4, 16)])
    assert detector.shown == 3


class Recording(torch.nn.Module):
    """Finds nothing in any image, and keeps each image's mean: which images it was shown."""

    def __init__(self):
        super().__init__()
        self.means = []

    def forward(self, images):
        self.means += [round(float(image.mean()), 4) for image in images]
        nothing = {"boxes": torch.zeros(0, 4), "labels": torch.zeros(0, dtype=torch.int64), "scores": torch.zeros(0)}
        return [nothing for _ in images]


def test_the_method_table_gives_each_row_its_own_views():
    rng = np.random.default_rng(0)
    images = [rng.integers(0, 255, (32, 32, 3), dtype=np.uint8) for _ in range(2)]
    masks = [np.zeros((32, 32), dtype=bool) for _ in images]
    masks[0][8:24, 12:20], masks[1][4:12, 4:28] = True, True
    predicted = [np.roll(mask, 3, axis=1) for mask in masks]  # whitens other pixels than the true masks
    part = view_part([View(i, None, m, TRUTHS[0]) for i, m in zip(images, masks, strict=True)], predicted)
    maskgd, whole = Recording(), Recording()
    rows = Methods(19, maskgd, whole, {"opening": 10, "jaw": 4}).predict_all(part)

    def means(pictures):
        return [round(float(to_tensor(picture).mean()), 4) for picture in pictures]

    assert maskgd.means == means(part["whitened"]) + means(part["true_whitened"]) and whole.means == means(images)
    assert rows["maskgd"] == rows["whole_image"] == [None, None]
    assert rows["heuristic"] == [principal_axis_grasp(m, opening=10, jaw=4) for m in predicted]
    assert rows["heuristic_gt_mask"] == [principal_axis_grasp(m, opening=10, jaw=4) for m in masks]
    assert list(Methods(19, maskgd=maskgd).predict_all(part, ("maskgd_gt_mask",))) == ["maskgd_gt_mask"]
    with pytest.raises(ValueError, match="whole_image detector"):
        Methods(19, maskgd=maskgd).predict_all(part)


def test_threshold_sweeps_tighten_monotonically_and_cross_where_expected():
    # Every prediction overlaps its truth with Jaccard 0.3 and is turned by 12 degrees.
    predictions = [Grasp(t[0].x, t[0].y, t[0].theta + 12, t[0].w, t[0].h * 0.3) for t in TRUTHS]
    sweeps = threshold_sweeps(predictions, TRUTHS)
    jaccard = {p["threshold"]: p["accuracy"] for p in sweeps["jaccard"]}
    angle = {p["threshold"]: p["accuracy"] for p in sweeps["angle"]}
    assert jaccard[0.25] == jaccard[0.275] == 1.0 and jaccard[0.30] == jaccard[0.35] == 0.0
    assert angle[10] == 0.0 and angle[15] == angle[30] == 1.0


def test_angle_confusion_pairs_the_prediction_with_the_truth_it_overlaps_most():
    truths = [[Grasp(50, 50, 0, 30, 14), Grasp(120, 50, 60, 30, 14)]]
    prediction = Grasp(118, 51, 40, 30, 14)  # on the second truth, in another angle bin
    (row,) = angle_confusion([prediction], truths, bins=19)
    assert row == {"actual": int(encode_angle(60, 19)), "predicted": int(encode_angle(40, 19))}
    assert angle_confusion([None], truths, bins=19) == []


def test_heuristic_closes_across_a_bar_and_misses_a_ring():
    bar = fill([np.array([[200, 230], [440, 250], [438, 270], [198, 250]], dtype=np.float64)])
    grasp = principal_axis_grasp(bar)
    # The bar runs at about -4.8 degrees on screen (y down): the jaws close across it, at about 85.
    assert abs(((grasp.theta - 85.2 + 90) % 180) - 90) < 2
    assert (grasp.x, grasp.y) == pytest.approx((319, 250), abs=2) and (grasp.w, grasp.h) == (25.0, 12.0)
    ring = fill([part + [320, 240] for part in annulus(60, 40)])
    centre = principal_axis_grasp(ring)
    assert not ring[int(centre.y), int(centre.x)]  # the centroid of a ring is in its hole
    assert principal_axis_grasp(np.zeros((10, 10), dtype=bool)) is None


class OraclePipeline:
    """Answers every target with a grasp of the object under the pixel, or of another object."""

    def __init__(self, scenes_dir, wrong: bool = False):
        self.scenes_dir, self.wrong = scenes_dir, wrong

    def predict(self, rgb, depth=None, target="all", top_k=5):
        rgb_path = next(p for p in self.scenes_dir.rglob("pcd*r.png") if np.array_equal(read_rgb(p), rgb))
        instances, objects = read_scene_objects(rgb_path)
        if target == "all":  # everything: the objects' grasps, each scored by its object's order
            grasps = [ScoredGrasp(o.grasps[0], 1.0 - 0.1 * k) for k, o in enumerate(objects)]
            if self.wrong:  # scores that rank another object's grasp first
                grasps = [ScoredGrasp(g.grasp, 1 - g.score) for g in grasps]
            whole = DetectedObject(0, int((instances > 0).sum()), (0, 0, 1, 1), instances > 0, tuple(grasps), True)
            return Prediction(rgb.shape[1], rgb.shape[0], (whole,))
        x, y = target
        named = next(o for o in objects if o.instance == instances[int(y), int(x)])
        chosen = next(o for o in objects if o is not named) if self.wrong else named
        found = DetectedObject(0, 1, (0, 0, 1, 1), instances > 0, (ScoredGrasp(chosen.grasps[0], 0.9),), True)
        return Prediction(rgb.shape[1], rgb.shape[0], (found,))


def test_target_successes_score_the_named_object_only(tmp_path):
    config = SyntheticConfig(images=60)
    generate_multi_object(tmp_path / "multi", config, scenes=3, object_ids=range(40, 60), objects_per_scene=(2, 3))
    scenes = tmp_path / "multi"
    right = target_successes(OraclePipeline(scenes), scenes)
    assert all(success for _, success in right)
    assert not any(success for _, success in target_successes(OraclePipeline(scenes, wrong=True), scenes))
    # Each target named with its scene, a scene once per object in it.
    objects = {entry.sample_id: len(read_scene_objects(entry.rgb_path)[1]) for entry in read_cornell(scenes).entries}
    assert Counter(scene for scene, _ in right) == objects
    # Told the target, the best grasp centred on the named object counts, whatever scored higher elsewhere.
    on_target = target_successes(OraclePipeline(scenes, wrong=True), scenes, on_target=True)
    assert on_target and all(success for _, success in on_target)
