"""Same inputs, same bytes: what the data stages write depends on their inputs and parameters alone,
not on the number of worker processes, which worker ran what, or what ran before in the process."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import yaml

from maskgd.data import read_cornell
from maskgd.labeller import label_mask

from conftest import dvc, make_project, set_param

DATA_STAGES = ("download", "mask_label", "split", "augment")


def stage_outputs(project) -> dict[str, dict[str, str]]:
    """Each data stage's outputs and their hashes, as the project's dvc.lock records them."""
    lock = yaml.safe_load((project / "dvc.lock").read_text())["stages"]
    return {stage: {out["path"]: out["md5"] for out in lock[stage]["outs"]} for stage in DATA_STAGES}


@pytest.mark.slow  # a second build of the data stages; the generator's own worker test is in the default lane
def test_data_stages_write_the_same_bytes_with_one_or_two_workers(data_project, tmp_path):
    two_workers = make_project(tmp_path / "workers2", workers=2)
    dvc(two_workers, "repro", "augment")
    one, two = stage_outputs(data_project), stage_outputs(two_workers)  # the shared build has one
    assert one == two
    assert all(one[stage] for stage in DATA_STAGES)  # every stage has outputs to compare


@pytest.mark.slow  # the worker-count test above covers most of it
def test_a_stage_run_again_writes_the_same_bytes(project):
    dvc(project, "repro", "augment")
    first = stage_outputs(project)
    set_param(project, "mask_label.workers", 2)  # a parameter the stage reads: it must run again
    assert "Running stage 'mask_label'" in dvc(project, "repro", "augment")
    assert stage_outputs(project)["mask_label"] == first["mask_label"]


def test_labeller_does_not_depend_on_what_ran_before(synthetic_root):
    samples = list(read_cornell(synthetic_root))
    fresh = [label_mask(s.rgb, s.grasps, s.depth, s.background).mask for s in samples]
    # An unrelated GrabCut draws from OpenCV's random generator before each labelling.
    noise = np.random.default_rng(1).integers(0, 255, (60, 60, 3), dtype=np.uint8)
    labels = np.full((60, 60), cv2.GC_PR_FGD, np.uint8)
    labels[:5] = cv2.GC_BGD
    after_other_work = []
    for sample in samples:
        cv2.grabCut(noise, labels.copy(), None, np.zeros((1, 65)), np.zeros((1, 65)), 1, cv2.GC_INIT_WITH_MASK)
        after_other_work.append(label_mask(sample.rgb, sample.grasps, sample.depth, sample.background).mask)
    assert all(np.array_equal(a, b) for a, b in zip(fresh, after_other_work, strict=True))
