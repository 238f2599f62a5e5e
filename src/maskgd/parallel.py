"""Worker processes for the stages that use several (generation, labelling, augmentation)."""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor

import cv2
from threadpoolctl import threadpool_limits


def _one_thread_each() -> None:
    # The pool already has a worker per core: a worker's own OpenCV and BLAS threads only fight the
    # others' (OpenBLAS's spin-waits most), so that two labelling workers ran slower than one.
    cv2.setNumThreads(1)
    threadpool_limits(1)


def process_pool(workers: int) -> ProcessPoolExecutor:
    """A pool of ``workers`` processes, each running one thread. Its workers start from a clean server
    process, not forked from this one: a forked worker inherits OpenCV's and PyTorch's thread-pool
    locks as the parent's threads held them, and one hung for good inside cv2 in the test suite,
    after earlier tests had used OpenCV's threads."""
    return ProcessPoolExecutor(
        workers, mp_context=multiprocessing.get_context("forkserver"), initializer=_one_thread_each
    )


def map_in_processes(function: Callable, arguments: Sequence[tuple], workers: int, chunksize: int = 1) -> list:
    """``function(*args)`` for each tuple of ``arguments``, in order: in a :func:`process_pool` of
    ``workers`` where there is more than one, in this process otherwise."""
    if workers <= 1:
        return [function(*args) for args in arguments]
    with process_pool(workers) as pool:
        return list(pool.map(function, *zip(*arguments, strict=True), chunksize=chunksize))
