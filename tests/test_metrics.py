import numpy as np
import pytest
import shapely

from maskgd.grasp import Grasp, as_array, corners_from_array
from maskgd.metrics import (
    MAX_ANGLE,
    MIN_JACCARD,
    image_successes,
    jaccard,
    jaccard_matrix,
    jaccards_within_angle,
    match_matrix,
    rectangle_match,
    top1_accuracy,
    top1_jaccards,
    top1_successes,
)


def shapely_jaccard(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Independent exact IoU: shapely polygons of the same corners."""
    a, b = np.broadcast_arrays(a, b)
    shape = a.shape[:-1]
    pa = shapely.polygons(corners_from_array(a.reshape(-1, 5))).reshape(shape)
    pb = shapely.polygons(corners_from_array(b.reshape(-1, 5))).reshape(shape)
    inter = shapely.area(shapely.intersection(pa, pb))
    return inter / (shapely.area(pa) + shapely.area(pb) - inter)


def random_grasps(rng, n):
    return np.column_stack(
        [
            rng.uniform(80, 120, n),
            rng.uniform(80, 120, n),
            rng.uniform(-90, 90, n),
            rng.uniform(5, 60, n),
            rng.uniform(5, 40, n),
        ]
    )


def test_identical_rectangles_match():
    g = Grasp(100, 100, 20, 50, 20)
    assert jaccard(g, g) == pytest.approx(1.0)
    assert rectangle_match(g, [g])


def test_angle_threshold():
    truth = Grasp(100, 100, 0, 60, 20)
    # Long thin rectangles at the same centre keep a high IoU only for small angles; use squares to
    # isolate the angle criterion (a square turned by any angle overlaps well).
    square = Grasp(100, 100, 0, 40, 40)
    assert jaccard(square, Grasp(100, 100, 31, 40, 40)) > MIN_JACCARD
    assert not rectangle_match(Grasp(100, 100, 31, 40, 40), [square])
    assert rectangle_match(Grasp(100, 100, 29, 40, 40), [square])
    assert rectangle_match(Grasp(100, 100, 180, 60, 20), [truth])
    assert rectangle_match(Grasp(100, 100, 179, 60, 20), [truth])  # 1 degree apart, across the wrap


def test_known_jaccard_values():
    # Two 10x10 squares offset by 5: intersection 50, union 150.
    assert jaccard(Grasp(5, 5, 0, 10, 10), Grasp(10, 5, 0, 10, 10)) == pytest.approx(1 / 3)
    # A square and itself turned 45 degrees: IoU is sqrt(2) / 2.
    assert jaccard(Grasp(0, 0, 0, 10, 10), Grasp(0, 0, 45, 10, 10)) == pytest.approx(np.sqrt(2) / 2)
    assert jaccard(Grasp(0, 0, 0, 10, 10), Grasp(100, 0, 0, 10, 10)) == 0.0


def test_jaccard_threshold_is_strict():
    # Offset 6 of two 10x10 squares: intersection 40, union 160, IoU exactly 0.25.
    a, b = Grasp(5, 5, 0, 10, 10), Grasp(11, 5, 0, 10, 10)
    assert jaccard(a, b) == pytest.approx(0.25, abs=1e-12)
    assert not rectangle_match(a, [b], min_jaccard=0.25 + 1e-9)
    assert rectangle_match(Grasp(10.9, 5, 0, 10, 10), [b])


def test_agrees_with_shapely_on_random_pairs():
    rng = np.random.default_rng(0)
    a, b = random_grasps(rng, 1500), random_grasps(rng, 1500)
    ours = np.array([jaccard(Grasp(*p), Grasp(*t)) for p, t in zip(a, b, strict=True)])
    reference = shapely_jaccard(a, b)
    np.testing.assert_allclose(ours, reference, atol=1e-7)
    np.testing.assert_allclose(jaccard_matrix(a[:40], b[:30]), shapely_jaccard(a[:40, None], b[None, :30]), atol=1e-7)
    angle_ok = np.abs(((a[:, 2] - b[:, 2] + 90) % 180) - 90) < MAX_ANGLE
    decided = np.abs(reference - MIN_JACCARD) > 1e-7  # leave out floating-point ties at the threshold
    ours_match = np.array([rectangle_match(Grasp(*p), [Grasp(*t)]) for p, t in zip(a, b, strict=True)])
    np.testing.assert_array_equal(ours_match[decided], (angle_ok & (reference > MIN_JACCARD))[decided])
    assert 0.05 < ours_match.mean() < 0.95  # the sample exercises both outcomes


def test_match_any_of_several_truths():
    truths = [Grasp(0, 0, 0, 40, 10), Grasp(200, 200, 80, 40, 10)]
    assert rectangle_match(Grasp(201, 199, 85, 42, 12), truths)
    assert not rectangle_match(Grasp(100, 100, 0, 40, 10), truths)
    assert match_matrix(as_array([Grasp(0, 0, 0, 40, 10)]), truths).tolist() == [[True, False]]
    turned = Grasp(0, 0, MAX_ANGLE, 40, 10)  # overlaps the first truth, at the angle the metric refuses
    assert jaccard(turned, truths[0]) > MIN_JACCARD
    np.testing.assert_allclose(jaccards_within_angle([Grasp(0, 0, 0, 40, 10), turned], truths), [[1, 0], [0, 0]])
    assert not rectangle_match(Grasp(0, 0, 0, 40, 10), [])


def test_top1_accuracy_counts_missing_predictions_as_failures():
    truths = [[Grasp(50, 50, 0, 30, 10)], [Grasp(50, 50, 45, 30, 10)], [Grasp(10, 10, 0, 20, 10)]]
    predictions = [Grasp(51, 50, 5, 30, 10), None, Grasp(10, 10, 60, 20, 10)]
    result = top1_accuracy(predictions, truths)
    assert (result.correct, result.total, result.without_prediction) == (1, 3, 1)
    assert result.accuracy == pytest.approx(1 / 3)
    with pytest.raises(ValueError, match="2 predictions for 3 images"):
        top1_accuracy(predictions[:2], truths)


def test_top1_jaccards_are_the_nearness_that_the_success_thresholds():
    truths = [
        [Grasp(50, 50, 0, 30, 10), Grasp(50, 50, 90, 30, 10)],
        [Grasp(50, 50, 45, 30, 10)],
        [],
        [Grasp(0, 0, 0, 9, 9)],
    ]
    half = Grasp(50, 55, 0, 30, 10)  # shifted by half its 10-pixel side: Jaccard 1/3 with the first truth
    predictions = [half, Grasp(50, 50, -45, 30, 10), Grasp(0, 0, 0, 9, 9), None]
    nearest = top1_jaccards(predictions, truths)
    # The second truth is nearer in area but not at the angle; a crossed grasp or no truth: 0.
    np.testing.assert_allclose(nearest, [1 / 3, 0, 0, 0], atol=1e-6)
    assert nearest[0] == pytest.approx(jaccard(half, truths[0][0]))
    rng = np.random.default_rng(3)
    predictions = [Grasp(*row) for row in random_grasps(rng, 200)]
    truths = [[Grasp(*row) for row in random_grasps(rng, int(n))] for n in rng.integers(0, 4, 200)]
    successes = np.array([rectangle_match(p, t) for p, t in zip(predictions, truths, strict=True)])
    np.testing.assert_array_equal(image_successes(predictions, truths), successes)
    np.testing.assert_array_equal(top1_successes(top1_jaccards(predictions, truths)), successes)
    assert top1_successes(np.array([MIN_JACCARD, np.nextafter(MIN_JACCARD, 1)])).tolist() == [False, True]
