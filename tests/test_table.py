import numpy as np
import pytest
from skimage.measure import ransac
from threadpoolctl import threadpool_info

import maskgd.table
from maskgd.data.cornell import read_rectangles
from maskgd.data.images import read_depth
from maskgd.grasp import as_array, corners_from_array
from maskgd.table import TableSurface, fit_table, table_height

from conftest import CORNELL_OFFICIAL, require


def oblique_range_image(tilt_deg: float, box_height_m: float, focal_px: float = 525.0):
    """A board 0.8 m from a pinhole camera tilted ``tilt_deg`` from looking straight down, as range
    (distance from the camera, as Cornell's ``d.tiff``), with a box of ``box_height_m`` on it; and
    the box's true height along each ray."""
    rows, cols = np.mgrid[0:240, 0:320].astype(np.float64)
    rays = np.stack([(cols - 160) / focal_px, (rows - 120) / focal_px, np.ones_like(rows)], axis=-1)
    rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
    tilt = np.radians(tilt_deg)
    normal = np.array([0.0, np.sin(tilt), np.cos(tilt)])  # towards the board, from the camera
    slant = rays @ normal
    box = np.zeros(rows.shape, dtype=bool)
    box[100:140, 140:190] = True
    depth = np.where(box, 0.8 - box_height_m, 0.8) / slant
    return depth.astype(np.float32), box, box_height_m / slant


@pytest.mark.parametrize("tilt_deg", [0.0, 45.0])
def test_table_height_on_an_oblique_range_image(tilt_deg):
    """A plane or a quadric fails here (at 45 degrees their residual reaches centimetres at the
    corners); so does a fit that the box pulls."""
    depth, box, expected = oblique_range_image(tilt_deg, 0.04)
    height = table_height(depth)
    assert np.abs(height[~box]).max() < 0.002
    assert np.abs(height[box] - expected[box]).max() < 0.002


def test_table_height_of_a_plane_with_an_object():
    rows, cols = np.mgrid[0:120, 0:160].astype(np.float32)
    depth = 0.7 + 0.0005 * rows - 0.0002 * cols
    depth[40:70, 60:100] -= 0.04
    height = table_height(depth)
    assert np.allclose(height[40:70, 60:100], 0.04, atol=1e-5)
    assert np.abs(height[:30]).max() < 1e-5


def test_the_surface_is_its_cubic_at_every_pixel():
    """Each term ``x^i y^j`` (coordinates centred and scaled by the width) lands on its own pixels:
    the surface evaluated term by term at a few pixels, against the frame-wide evaluation."""
    powers = [(i, j) for i in range(4) for j in range(4 - i)]
    coefficients = np.random.default_rng(0).normal(0, 0.1, len(powers))
    height, width = 48, 64
    surface = TableSurface(coefficients, (height, width)).depth()
    for row, col in [(0, 0), (47, 63), (24, 32), (5, 50)]:
        x, y = (col - width / 2) / width, (row - height / 2) / width
        expected = sum(c * x**i * y**j for c, (i, j) in zip(coefficients, powers, strict=True))
        assert surface[row, col] == pytest.approx(expected, abs=1e-12)


def test_same_depth_same_surface():
    depth, _, _ = oblique_range_image(30.0, 0.03)
    depth += np.random.default_rng(0).normal(0, 0.001, depth.shape).astype(np.float32)
    assert np.array_equal(fit_table(depth).coefficients, fit_table(depth).coefficients)


@pytest.mark.parametrize("columns, band", [(maskgd.table._CUBIC, 0.01), (maskgd.table._PLANE, 0.03)])
def test_batched_consensus_is_scikit_images_ransac(columns, band):
    """The fit scores RANSAC's samples a block at a time for speed; it must keep scikit-image's draws,
    choice and stopping rule: the same inliers on a noisy board with a box (where certainty stops the
    draws early) and with a step to the floor beyond it, with few trials and with many."""
    board, _, _ = oblique_range_image(30.0, 0.04)
    board += np.random.default_rng(1).normal(0, 0.002, board.shape).astype(np.float32)
    stepped = board.copy()
    stepped[:, 250:] += 0.2
    rows, cols = np.mgrid[0:240:4, 0:320:4]
    terms = maskgd.table._terms(cols.ravel().astype(float), rows.ravel().astype(float), board.shape)[:, columns]
    for depth in (board, stepped):
        depths = depth[::4, ::4].ravel().astype(np.float64)
        for trials in (7, 300):
            _, expected = ransac((terms, depths), maskgd.table.Surface, len(columns), band, max_trials=trials, rng=0)
            assert np.array_equal(maskgd.table._consensus(terms, depths, band, trials), expected)


def test_unknown_depth_is_an_error():
    with pytest.raises(ValueError, match="fewer than 50 valid pixels"):
        fit_table(np.full((40, 40), np.nan, dtype=np.float32))


def test_the_official_cornell_board_is_flat_and_the_object_stands_on_it():
    """pcd0100 (a remote control on the board): a plane fitted to the range image leaves half the board
    more than 5 mm "above" itself, which the labeller took for the object."""
    frames = require(CORNELL_OFFICIAL) / "01"
    depth = read_depth(frames / "pcd0100d.tiff")
    grasps, _ = read_rectangles(frames / "pcd0100cpos.txt")
    height = table_height(depth)
    corners = corners_from_array(as_array(grasps)).reshape(-1, 2)
    (left, top), (right, bottom) = corners.min(axis=0).astype(int), corners.max(axis=0).astype(int)
    centres = np.round(as_array(grasps)[:, :2]).astype(int)
    board = np.zeros(depth.shape, dtype=bool)
    board[160:460, 120:520] = True  # below the wall at the back, inside the board's edges
    near_object = np.zeros(depth.shape, dtype=bool)
    near_object[top - 20 : bottom + 20, left - 20 : right + 20] = True
    assert np.mean(np.abs(height[board & ~near_object]) > 0.005) < 0.05
    assert np.median(height[centres[:, 1], centres[:, 0]]) > 0.01


def test_table_height_where_the_floor_cuts_the_table():
    """The board's edge across the frame, the floor 15 cm below beyond it on a third of the view: a
    cubic sampled at random alone straddles the two (a quarter of this table off by more than 4 mm)."""
    rows, cols = np.mgrid[0:480, 0:640].astype(np.float32)
    depth = 0.7 + 0.00006 * (rows - 240) + 0.00002 * (cols - 320)
    floor = cols > 400 + 0.1 * rows
    depth[floor] += 0.15
    depth[200:260, 250:330] -= 0.03  # the object
    depth += np.random.default_rng(0).normal(0, 0.0008, depth.shape).astype(np.float32)
    height = table_height(depth)
    table = ~floor
    table[200:260, 250:330] = False
    assert np.mean(np.abs(height[table]) > 0.004) < 0.01


def blas_threads() -> list[int]:
    return [info["num_threads"] for info in threadpool_info() if info["user_api"] == "blas"]


def test_the_fit_runs_openblas_on_one_thread(monkeypatch):
    """On two threads OpenBLAS's spinning workers took the cores from PyTorch's, and the whole pipeline
    ran at half its speed: the fit holds numpy's BLAS to one thread, and lets it go afterwards."""
    threads = []

    def recording_consensus(*args, **kwargs):
        threads.extend(blas_threads())
        return consensus(*args, **kwargs)

    consensus = maskgd.table._consensus
    monkeypatch.setattr(maskgd.table, "_consensus", recording_consensus)
    depth, _, _ = oblique_range_image(20.0, 0.05)
    before = blas_threads()
    fit_table(depth)
    assert threads and set(threads) == {1}
    assert blas_threads() == before
