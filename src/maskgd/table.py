"""The table under the objects, from a depth image: the surface it makes and every pixel's height above it.

The table is the largest smooth surface in view, but not a plane in pixel-and-depth coordinates.
Cornell's camera looks at the board obliquely, and its ``d.tiff`` files hold each point's range
(its distance from the camera, as GG-CNN's converter writes them), not its depth along the optical
axis: a flat board then curves in both directions (on the official pcd0100 a plane fitted to the
bare board leaves 23 mm of residual, so half the board stands "above" it, and a quadric leaves a
quarter of it more than 5 mm off). A cubic in the pixel coordinates holds for range and depth alike
and for any tilt a camera over a table has. It is found by RANSAC, since the object, the floor
beyond the board's edge and a wall behind it must not pull the fit, then refined by least squares on
its inliers (:func:`fit_table`).

The RANSAC is scikit-image's (``skimage.measure.ransac``: its seeded draws, its choice of the best
sample, its stopping rule) with the samples scored a block at a time (:func:`_consensus`): one batched
solve and one matrix product per block instead of a least squares and a residual pass per sample. It
finds the same inliers, so the same surface, on every frame measured (the 61 Cornell frames, 400
synthetic views, the 28 Jacquard samples) in a little over half the time (``benchmarks/bench_table_fit.py``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from threadpoolctl import ThreadpoolController

# Grid points the surface is fitted on: about this many along the shorter side.
_GRID = 60
_SEED = 0
# The fits run OpenBLAS on one thread. Its small least squares are slower on two (the height channel of
# 789 training views: 17.9 against 13.8 s, the same bytes), and its threads, spinning after each call,
# take the cores from PyTorch's: the whole pipeline, a height channel then two networks a view, ran
# 7.2 images/s with two and 15.6 with one.
_BLAS = ThreadpoolController()
# Below this many valid grid points a cubic's ten coefficients are not worth fitting.
_MIN_PIXELS = 50
# A lower-order surface is preferred where it keeps this share of the cubic's inliers.
_SIMPLER_SUPPORT = 0.99
# RANSAC samples scored together: a block's residuals (6,400 grid points) stay in cache.
_BLOCK = 32


# The cubic's terms x^i y^j, i + j <= 3, and the lower-order ones among them.
_POWERS = [(i, j) for i in range(4) for j in range(4 - i)]
_CUBIC = list(range(len(_POWERS)))
_QUADRIC = [k for k, (i, j) in enumerate(_POWERS) if i + j <= 2]
_PLANE = [k for k, (i, j) in enumerate(_POWERS) if i + j <= 1]


def _coordinates(cols: np.ndarray, rows: np.ndarray, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Pixel columns and rows as the cubic's ``x`` and ``y``: centred, and scaled by the frame's width so
    that the coefficients are of one order."""
    height, width = shape
    return (cols - width / 2) / width, (rows - height / 2) / width


def _terms(cols: np.ndarray, rows: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """The cubic's ten terms at pixels ``(cols, rows)``."""
    x, y = _coordinates(cols, rows, shape)
    return np.stack([x**i * y**j for i, j in _POWERS], axis=-1)


@dataclass(frozen=True)
class Surface:
    """``depth = terms @ coefficients`` over the terms a fit used: a least squares on ``(terms,
    depths)``, as the refits (:func:`_grow`) and scikit-image's RANSAC fit it."""

    coefficients: np.ndarray

    @classmethod
    def from_estimate(cls, terms: np.ndarray, depths: np.ndarray) -> Surface | None:
        coefficients, _, rank, _ = np.linalg.lstsq(terms, depths, rcond=None)
        return cls(coefficients) if rank == terms.shape[1] else None

    def residuals(self, terms: np.ndarray, depths: np.ndarray) -> np.ndarray:
        return np.abs(terms @ self.coefficients - depths)


@dataclass(frozen=True)
class TableSurface:
    """The table as a cubic in the pixel coordinates of a frame of ``shape``."""

    coefficients: np.ndarray
    shape: tuple[int, int]

    def depth(self) -> np.ndarray:
        """The surface's depth at every pixel of the frame: ``sum_j y^j P_j(x)``, one cubic ``P_j`` of
        the column per power of the row, so the ten terms are never built per pixel (they cost a third
        of a Cornell frame's labelling)."""
        height, width = self.shape
        x, y = _coordinates(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64), self.shape)
        surface = np.zeros(self.shape)
        for j in range(4):
            along_row = sum(c * x**i for c, (i, power) in zip(self.coefficients, _POWERS, strict=True) if power == j)
            surface += y[:, None] ** j * along_row[None, :]
        return surface


def _grow(terms: np.ndarray, depths: np.ndarray, inliers: np.ndarray, steps) -> tuple[np.ndarray, np.ndarray] | None:
    """Least squares on ``inliers`` over each step's terms, then the points within its band of the
    fit are the next inliers; returns the last fit's cubic coefficients and inliers (None where the
    first step's points cannot fix its terms)."""
    grown = None
    for band, columns in steps:
        fit = Surface.from_estimate(terms[inliers][:, columns], depths[inliers])
        if fit is None:
            break
        inliers = fit.residuals(terms[:, columns], depths) < band
        coefficients = np.zeros(len(_POWERS))
        coefficients[columns] = fit.coefficients
        grown = coefficients, inliers
    return grown


def _trials_needed(inliers: int, points: int, sample: int) -> float:
    """Samples to draw before a sample of table points alone is certain to come (scikit-image's rule
    with its default stop probability of 1, so certain as float64 sees it): more the fewer points fit."""
    tiny = np.spacing(1)
    if inliers == 0:
        return np.inf
    miss = np.clip(1 - (inliers / points) ** sample, tiny, 1 - tiny)
    return float(np.ceil(np.log(tiny) / np.log(miss)))


def _sample_fits(terms: np.ndarray, depths: np.ndarray, picks: np.ndarray) -> np.ndarray:
    """Each sample's exact surface (a row of coefficients per row of ``picks``), NaN where a sample's
    points fix none (they lie where the terms vanish together), which then holds no inlier."""
    try:
        return np.linalg.solve(terms[picks], depths[picks][..., None])[..., 0]
    except np.linalg.LinAlgError:
        fits = [Surface.from_estimate(terms[pick], depths[pick]) for pick in picks]
        return np.stack([np.full(terms.shape[1], np.nan) if fit is None else fit.coefficients for fit in fits])


def _consensus(terms: np.ndarray, depths: np.ndarray, band: float, trials: int) -> np.ndarray | None:
    """RANSAC's inliers: the points within ``band`` of the surface through the best of up to ``trials``
    random samples of as many points as there are terms (more inliers, then less squared residual),
    drawn and chosen as :func:`skimage.measure.ransac` does with ``rng=_SEED``; None if none holds one."""
    points, size = terms.shape
    rng = np.random.default_rng(_SEED)
    best_count, best_sum, best = 0, np.inf, None
    drawn, limit = 0, float(trials)
    while drawn < limit:
        picks = np.stack([rng.choice(points, size, replace=False) for _ in range(int(min(_BLOCK, limit - drawn)))])
        residuals = np.abs(terms @ _sample_fits(terms, depths, picks).T - depths[:, None])
        within = residuals < band
        counts = np.count_nonzero(within, axis=0).tolist()
        sums = np.einsum("ij,ij->j", residuals, residuals).tolist()
        for trial, (count, squares) in enumerate(zip(counts, sums, strict=True)):
            drawn += 1
            if count > best_count or (count == best_count and squares < best_sum):
                best_count, best_sum, best = count, squares, within[:, trial]
                limit = min(limit, _trials_needed(best_count, points, size))
            if drawn >= limit:
                break
    return best if best_count else None


def fit_table(depth: np.ndarray, inlier_m: float = 0.005, trials: int = 300) -> TableSurface:
    """The table's surface in ``depth`` (metres; zero, negative or NaN where unknown), fitted on a
    grid of the frame from two starts, the one that ends with the more points within ``inlier_m``
    kept: a cubic by RANSAC (its band twice ``inlier_m``), which finds a board that curves across
    the whole frame, and a plane by RANSAC in a band six times as wide, grown to a quadric and then a
    cubic, which finds a table that a step (the floor beyond its edge) cuts, where a cubic sampled
    at random straddles the two."""
    with _BLAS.limit(limits=1, user_api="blas"):
        return _fit_table(depth, inlier_m, trials)


def _fit_table(depth: np.ndarray, inlier_m: float, trials: int) -> TableSurface:
    shape = depth.shape
    step = max(1, min(shape) // _GRID)
    rows, cols = np.mgrid[0 : shape[0] : step, 0 : shape[1] : step]
    samples = depth[::step, ::step].astype(np.float64)
    valid = np.isfinite(samples) & (samples > 0)
    if valid.sum() < _MIN_PIXELS:
        raise ValueError(f"the depth image has fewer than {_MIN_PIXELS} valid pixels: no table surface can be fitted")
    terms = _terms(cols[valid].astype(np.float64), rows[valid].astype(np.float64), shape)
    depths = samples[valid]
    starts = []
    cubic_inliers = _consensus(terms, depths, 2 * inlier_m, trials)
    if cubic_inliers is not None:
        starts.append(_grow(terms, depths, cubic_inliers, [(inlier_m, _CUBIC)] * 3))
    plane_inliers = _consensus(terms[:, _PLANE], depths, 6 * inlier_m, trials)
    if plane_inliers is not None:
        ladder = [(3 * inlier_m, _QUADRIC), (1.6 * inlier_m, _CUBIC), (inlier_m, _CUBIC), (inlier_m, _CUBIC)]
        starts.append(_grow(terms, depths, plane_inliers, ladder))
    starts = [start for start in starts if start is not None]
    if not starts:
        raise ValueError("no table surface fits the depth image")
    coefficients, inliers = max(starts, key=lambda start: start[1].sum())
    # The simplest surface that holds as many of the table's points: beyond them (the floor past the
    # board's edge) a cubic that nothing holds bends away, and a plane does not.
    for columns in (_PLANE, _QUADRIC):
        simpler = _grow(terms, depths, inliers, [(inlier_m, columns)] * 2)
        if simpler is not None and simpler[1].sum() >= _SIMPLER_SUPPORT * inliers.sum():
            coefficients = simpler[0]
            break
    return TableSurface(coefficients, shape)


def table_height(depth: np.ndarray, inlier_m: float = 0.005) -> np.ndarray:
    """Height above the table (:func:`fit_table`) of every pixel, in the depth's units, 0 where the
    depth is unknown. Along each pixel's ray for range images, which scales it by the ray's slant."""
    raised = fit_table(depth, inlier_m).depth() - depth  # the camera looks down: nearer is higher
    return np.where(np.isfinite(raised) & (depth > 0), raised, 0).astype(np.float32)
