"""Worker processes for the stages that use several (generation, labelling, augmentation)."""

from __future__ import annotations

import multiprocessing
from concurrent.futures import ProcessPoolExecutor


def process_pool(workers: int) -> ProcessPoolExecutor:
    """A pool whose workers start from a clean server process, not forked from this one: a forked
    worker inherits OpenCV's and PyTorch's thread-pool locks as the parent's threads held them, and
    one hung for good inside cv2 in the test suite, after earlier tests had used OpenCV's threads."""
    return ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("forkserver"))
