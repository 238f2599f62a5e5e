"""The benchmarks' own helpers: the fresh clone they time in, and the figures they read off a CI log."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import bench_suite  # noqa: E402
import common  # noqa: E402


@pytest.fixture
def shared(tmp_path, monkeypatch):
    """A ``../shared`` of the checkout's, somewhere else than where the clone goes."""
    folder = tmp_path / "checkout_side" / "shared"
    folder.mkdir(parents=True)
    monkeypatch.setattr(common, "SHARED", folder)
    return folder


def test_a_fresh_clone_holds_the_committed_files_and_sees_the_shared_folder(tmp_path, shared):
    clone = common.fresh_clone(tmp_path / "scratch" / "maskgd")
    assert (clone / "dvc.yaml").is_file() and (clone / ".git").is_dir()
    assert (clone.parent / "shared").resolve() == shared.resolve()


def test_a_fresh_clone_leaves_a_shared_folder_already_beside_it(tmp_path, shared):
    own = tmp_path / "scratch" / "shared"
    own.mkdir(parents=True)
    common.fresh_clone(tmp_path / "scratch" / "maskgd")
    assert not own.is_symlink()
    common.fresh_clone(tmp_path / "bare" / "maskgd", see_shared=False)
    assert not (tmp_path / "bare" / "shared").exists()


LOG = """== lane 1 of 2: make test (the default suite)
.venv/bin/ruff check .
============================= slowest 3 durations ==============================
36.70s call     tests/test_pipeline.py::test_resume
23.90s call     tests/test_predict.py::test_serve
0.50s setup    tests/test_frames.py::test_read
=============== 263 passed, 8 deselected in 357.55s (0:05:57) ================
== lane 2 of 2: make test-slow (the tests marked slow)
tests/test_pipeline.py ..
"""


def test_each_lane_of_a_ci_log_gives_its_counts_seconds_and_slowest_tests():
    lanes = bench_suite.lane_figures(LOG, slowest=2)
    assert lanes["make test"] == {
        "finished": True,
        "passed": 263,
        "deselected": 8,
        "pytest_seconds": 357.55,
        "slowest": ["36.70s call tests/test_pipeline.py::test_resume", "23.90s call tests/test_predict.py::test_serve"],
    }
    assert lanes["make test-slow"] == {"finished": False}  # a lane cut off before pytest's summary
