import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from maskgd.grasp import (
    BACKGROUND_LABEL,
    DEFAULT_ANGLE_BINS,
    Grasp,
    angle_difference,
    array_from_corners,
    as_array,
    corners_from_array,
    decode_angle,
    encode_angle,
    from_detections,
    to_detection_targets,
    turn_quarters,
    wrap_angle,
)

coordinates = st.floats(-1000, 1000, allow_nan=False)
angles = st.floats(-720, 720, allow_nan=False)
sizes = st.floats(0.5, 400, allow_nan=False)
grasps = st.builds(Grasp, coordinates, coordinates, angles, sizes, sizes)
bin_counts = st.integers(1, 36)


def assert_same_grasp(a: Grasp, b: Grasp, angle_tol: float = 1e-6) -> None:
    np.testing.assert_allclose([a.x, a.y, a.w, a.h], [b.x, b.y, b.w, b.h], atol=1e-6, rtol=1e-9)
    assert angle_difference(a.theta, b.theta) <= angle_tol


@given(angles)
def test_wrap_angle_lands_in_half_turn(theta):
    wrapped = wrap_angle(theta)
    assert -90 <= wrapped < 90
    assert angle_difference(wrapped, theta) < 1e-9


def test_wrap_angle_edges():
    assert wrap_angle(90.0) == -90.0
    assert wrap_angle(-90.0) == -90.0
    assert wrap_angle(-1e-17 - 90.0) < 90.0
    np.testing.assert_allclose(wrap_angle(np.array([180.0, 270.0, -135.0])), [0.0, -90.0, 45.0])


@given(grasps)
def test_corners_round_trip(grasp):
    assert_same_grasp(Grasp.from_corners(grasp.corners()), grasp)


@given(grasps)
def test_corners_follow_cornell_order(grasp):
    p0, p1, p2, p3 = grasp.corners()
    assert np.hypot(*(p1 - p0)) == pytest.approx(grasp.w, rel=1e-9, abs=1e-9)
    assert np.hypot(*(p2 - p1)) == pytest.approx(grasp.h, rel=1e-9, abs=1e-9)
    np.testing.assert_allclose((p0 + p2) / 2, [grasp.x, grasp.y], atol=1e-9)


def test_angle_is_counter_clockwise_on_screen():
    # theta = 0 opens along +x; theta = 90 opens toward the top of the image (y decreasing).
    p0, p1, _, _ = Grasp(100, 100, 0, 40, 10).corners()
    np.testing.assert_allclose(p1 - p0, [40, 0], atol=1e-12)
    p0, p1, _, _ = Grasp(100, 100, 89.999999, 40, 10).corners()
    np.testing.assert_allclose(p1 - p0, [0, -40], atol=1e-5)
    p0, p1, _, _ = Grasp(100, 100, 30, 40, 10).corners()
    assert (p1 - p0)[0] > 0 and (p1 - p0)[1] < 0


def test_half_turn_is_the_same_grasp():
    a, b = Grasp(10, 20, 30, 40, 10), Grasp(10, 20, 210, 40, 10)
    assert a == b
    assert Grasp(0, 0, 90, 5, 5).theta == -90


@given(grasps, bin_counts)
def test_detection_targets_round_trip_within_a_bin(grasp, bins):
    label, box = grasp.to_detection(bins)
    assert 1 <= label <= bins
    back = Grasp.from_detection(label, box, bins)
    np.testing.assert_allclose([back.x, back.y, back.w, back.h], [grasp.x, grasp.y, grasp.w, grasp.h], atol=1e-6)
    assert angle_difference(back.theta, grasp.theta) <= 90.0 / bins + 1e-9


@given(bin_counts, st.data())
def test_encode_decode_bins(bins, data):
    index = data.draw(st.integers(0, bins - 1))
    assert int(encode_angle(decode_angle(index, bins), bins)) == index
    theta = data.draw(angles)
    assert angle_difference(decode_angle(encode_angle(theta, bins), bins), theta) <= 90.0 / bins + 1e-9


def test_nineteen_bins_cover_the_half_turn_equally():
    centres = decode_angle(np.arange(DEFAULT_ANGLE_BINS))
    np.testing.assert_allclose(np.diff(centres), 180 / 19)
    assert centres[0] == pytest.approx(-90 + 90 / 19)
    assert encode_angle(-90.0) == 0 and encode_angle(89.99) == 18
    assert encode_angle(90.0) == 0  # +90 is -90


def test_box_is_the_unrotated_rectangle():
    assert Grasp(50, 40, 70, 30, 10).box() == (35.0, 35.0, 65.0, 45.0)


def test_array_paths_agree_with_grasp_methods():
    rng = np.random.default_rng(0)
    array = np.column_stack(
        [
            rng.uniform(0, 640, 50),
            rng.uniform(0, 480, 50),
            rng.uniform(-90, 90, 50),
            rng.uniform(5, 80, 50),
            rng.uniform(5, 40, 50),
        ]
    )
    corners = corners_from_array(array)
    for row, points in zip(array, corners, strict=True):
        np.testing.assert_allclose(Grasp(*row).corners(), points)
    np.testing.assert_allclose(array_from_corners(corners), array, atol=1e-9)
    labels, boxes = to_detection_targets(array)
    back = from_detections(labels, boxes)
    np.testing.assert_allclose(back[:, [0, 1, 3, 4]], array[:, [0, 1, 3, 4]], atol=1e-9)
    assert as_array([]).shape == (0, 5)


@pytest.mark.parametrize(
    "values", [(np.nan, 0, 0, 10, 10), (0, 0, np.inf, 10, 10), (0, 0, 0, 0, 10), (0, 0, 0, 10, -1)]
)
def test_invalid_grasps_are_rejected(values):
    with pytest.raises(ValueError):
        Grasp(*values)


def test_invalid_corners_and_labels_are_rejected():
    with pytest.raises(ValueError, match="finite"):
        Grasp.from_corners([[0, 0], [1, 0], [1, np.nan], [0, 1]])
    with pytest.raises(ValueError, match="background"):
        from_detections([BACKGROUND_LABEL], [[0, 0, 1, 1]])
    with pytest.raises(ValueError, match="out of range"):
        decode_angle(19)


@given(grasps, st.integers(-5, 5))
def test_quarter_turns_round_trip(grasp, turns):
    width, height = 320.0, 200.0  # not square: each turn swaps the sides
    turned_size = (height, width) if turns % 2 else (width, height)
    back = turn_quarters(turn_quarters(as_array([grasp]), turns, width, height), -turns, *turned_size)
    assert_same_grasp(Grasp(*back[0]), grasp, angle_tol=1e-6)


@pytest.mark.parametrize("turns", [1, 2, 3, -1])
def test_quarter_turns_follow_the_image_turned_by_rot90(turns):
    # Two lit pixels: a grasp's centre and a point along its closing direction.
    height, width = 40, 60
    grasp = Grasp(20.5, 12.5, 0.0, 20, 6)  # closes along +x, at pixel (row 12, col 20)
    image = np.zeros((height, width), dtype=np.uint8)
    image[12, 20], image[12, 30] = 1, 2  # centre, and 10 px along the closing direction
    turned = np.rot90(image, turns)
    (cy,), (cx,) = np.nonzero(turned == 1)
    (py,), (px,) = np.nonzero(turned == 2)
    expected = Grasp(*turn_quarters(as_array([grasp]), turns, width, height)[0])
    np.testing.assert_allclose([expected.x, expected.y], [cx + 0.5, cy + 0.5])
    seen = wrap_angle(np.degrees(np.arctan2(-(py - cy), px - cx)))  # counter-clockwise on screen
    assert angle_difference(expected.theta, seen) < 1e-9
