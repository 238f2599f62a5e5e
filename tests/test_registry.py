import subprocess
import threading

import pytest

from maskgd.cli import main as cli
from maskgd.evaluation import render_report
from maskgd.registry import (
    CHALLENGER,
    CHAMPION,
    RegistryError,
    describe,
    measured_elsewhere,
    promote,
    promote_evaluated,
    record_and_promote,
)
from maskgd.tracking import GRASP, SEGMENTER, git_commit, use_store


@pytest.fixture
def registry(mlflow_root):
    client = use_store(mlflow_root)
    client.create_registered_model("m")
    for _ in range(4):
        client.create_model_version("m", source=str(mlflow_root / "artifact"))
    return client


def aliases(client):
    versions = (client.get_model_version("m", v.version) for v in client.search_model_versions("name='m'"))
    return {str(v.version): sorted(v.aliases) for v in versions}


def test_first_becomes_champion_better_replaces_worse_stays_challenger(registry):
    assert record_and_promote(registry, "m", "1", 0.90, "s").promoted
    assert aliases(registry)["1"] == [CHALLENGER, CHAMPION]
    worse = record_and_promote(registry, "m", "2", 0.85, "s")
    assert not worse.promoted and worse.champion_before == "1" and worse.champion_score_before == 0.90
    assert aliases(registry) == {"1": [CHAMPION], "2": [CHALLENGER], "3": [], "4": []}
    assert record_and_promote(registry, "m", "3", 0.90, "s").promoted  # ties go to the newer version
    assert aliases(registry)["3"] == [CHALLENGER, CHAMPION]
    # A champion measured on another split cannot be compared: the new measurement takes over.
    assert record_and_promote(registry, "m", "4", 0.10, "other split").promoted
    assert registry.get_model_version("m", "4").tags["test_split"] == "other split"


def test_a_champion_measured_on_another_split_is_compared_by_its_score_on_this_one(registry):
    assert record_and_promote(registry, "m", "1", 0.90, "synthetic:image_wise").promoted
    assert measured_elsewhere(registry, ["m"], "cornell", "object_wise") == ["m"]
    # Fine-tuned to other frames: on them the champion scores 0.75, the new version 0.70.
    worse = record_and_promote(registry, "m", "2", 0.70, "cornell:object_wise", champion_score=0.75)
    assert not worse.promoted and worse.champion_score_before == 0.75
    assert aliases(registry)["1"] == [CHAMPION]
    assert record_and_promote(registry, "m", "3", 0.75, "cornell:object_wise", champion_score=0.75).promoted
    assert measured_elsewhere(registry, ["m"], "cornell", "object_wise") == []
    # The champion's score there stays on it, for `maskgd models` to show beside the newer versions'.
    rows = {row["version"]: row for row in describe(registry)}
    assert rows["1"]["scores_elsewhere"] == {"cornell:object_wise": "0.750000"}
    assert rows["1"]["split"] == "synthetic:image_wise" and rows["3"]["scores_elsewhere"] == {}


def test_evaluated_versions_are_scored_by_their_row_on_the_primary_test(mlflow_root):
    client = use_store(mlflow_root)
    for name in (SEGMENTER, GRASP):
        client.create_registered_model(name)
        client.create_model_version(name, source=str(mlflow_root / "artifact"))
    metrics = {"segmentation_iou": 0.9, "image_wise": {"maskgd": 0.8}, "object_wise": {"maskgd": 0.7}}
    decisions = promote_evaluated(client, {SEGMENTER: "1", GRASP: "1"}, metrics, ["image_wise", "object_wise"], "s")
    assert [(d.name, d.score, d.promoted) for d in decisions] == [(SEGMENTER, 0.9, True), (GRASP, 0.8, True)]
    tags = client.get_model_version(GRASP, "1").tags
    assert tags["test_split"] == "s:image_wise"
    assert (tags["accuracy_image_wise"], tags["accuracy_object_wise"]) == ("0.8", "0.7")
    assert "accuracy_image_wise" not in client.get_model_version(SEGMENTER, "1").tags


def test_missing_versions_are_refused(registry, mlflow_root, capsys):
    with pytest.raises(RegistryError, match="no version 9"):
        record_and_promote(registry, "m", "9", 1.0, "s")
    with pytest.raises(RegistryError, match="no version 9"):
        promote(registry, "m", "9")
    assert cli(["promote", "m", "9", "--root", str(mlflow_root)]) == 1
    assert "model 'm' has no version 9" in capsys.readouterr().err
    assert cli(["promote", "m", "2", "--root", str(mlflow_root)]) == 0
    assert aliases(registry)["2"] == [CHAMPION]
    record_and_promote(registry, "m", "3", 0.80, "cornell:object_wise", champion_score=0.70)
    assert cli(["models", "--root", str(mlflow_root)]) == 0
    listed = capsys.readouterr().out.splitlines()
    # Version 2, the champion before version 3, scored 0.7 on version 3's split: listed under its row.
    below = listed[[line.split()[:2] for line in listed].index(["m", "2"]) + 1]
    assert below.split() == ["scored", "on", "0.7000", "cornell:object_wise"]
    assert any(line.split()[:3] == ["m", "3", "challenger,champion"] for line in listed)


def test_concurrent_promotions_leave_one_champion(registry):
    failures = []

    def promote_version(version: int) -> None:
        try:
            record_and_promote(registry, "m", str(version), 0.5 + version / 10, "s")
        except Exception as error:  # collected: a thread's exception would not fail the test
            failures.append(error)

    threads = [threading.Thread(target=promote_version, args=(v,)) for v in (1, 2, 3, 4)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert not failures
    holders = [v for v, a in aliases(registry).items() if CHAMPION in a]
    assert len(holders) == 1 and len([v for v, a in aliases(registry).items() if CHALLENGER in a]) == 1
    rows = describe(registry)
    assert [r["version"] for r in rows] == ["4", "3", "2", "1"] and all(r["score"] for r in rows)


def test_report_renders_like_the_paper_tables():
    def block(**accuracies):
        return accuracies | {
            "ci95": {k: [v - 0.05, min(v + 0.03, 1.0)] for k, v in accuracies.items()},
            "strict": {"angle15": {k: v - 0.1 for k, v in accuracies.items()}, "jaccard40": {"maskgd": 0.5}},
            "images": 80,
        }

    methods = dict(maskgd=0.95, maskgd_gt_mask=0.97, whole_image=0.9, heuristic=0.4, heuristic_gt_mask=0.45)
    metrics = {
        "image_wise": block(**methods),
        "object_wise": block(**methods),
        "pooled_test": block(**methods),
        "background_shift": block(maskgd=0.91, maskgd_gt_mask=0.96, whole_image=0.7, heuristic=0.3),
        "multi_object": {"maskgd": 0.8, "whole_image": 0.3, "whole_image_on_target": 0.6, "targets": 90},
        "segmentation_iou": 0.96,
        "fps": 12.5,
        "latency_ms": {"segment": 15.0, "detect": 65.0},
        "detection": {"turns": 1, "opening_check": {"weight": 0.2, "finger_margin": 3, "jaw_share": 0.5}},
    }
    metrics["pooled_test_by_family"] = {
        "clutter": {"images": 30, "segmentation_iou": 0.932, "maskgd": 0.9, "whole_image": 0.2, "ci95": {}},
    }
    metrics["background_shift"]["family"] = "stone"
    metrics["background_shift_by_family"] = {
        "clutter": {"images": 30, "segmentation_iou": 0.95, "maskgd": 0.95, "whole_image": 0.7, "ci95": {}},
    }
    report = render_report(metrics, "synthetic", "rgb")
    # Taken apart by family: the same scenes on their own tables and on the held-out ones.
    assert "| family (images) | method | own tables | on `stone` | drop |" in report
    assert "| clutter (30) | segmentation IoU | 0.932 | 0.950 | -0.018 |" in report
    assert "| | ours: whole-image detector | 20.0 | 70.0 | -50.0 |" in report
    assert "| | ours: Mask-GD with true masks (upper bound) | - | - | - |" in report
    assert "Both detectors: one look a view; Mask-GD's grasps re-scored by the opening check" in report
    assert "| **ours: Mask-GD (predicted masks)** | 95.0 (90.0-98.0) | 95.0 (90.0-98.0) | 12.5 (CPU) |" in report
    assert "| baseline: principal-axis heuristic (true masks) | 45.0 (40.0-48.0) | 45.0 (40.0-48.0) | - |" in report
    # Table III: pooled tests, after the shift, the drop.
    assert "| ours: whole-image detector | 90.0 (85.0-93.0) | 70.0 (65.0-73.0) | 20.0 |" in report
    assert "| ours: Mask-GD with true masks (upper bound) | 97.0 (92.0-100.0) | 96.0 (91.0-99.0) | 1.0 |" in report
    assert "| **ours: Mask-GD (predicted masks)** | 95.0 | 85.0 | 50.0 | 95.0 | 85.0 | 50.0 |" in report
    assert "| paper: Seg + Grasp | 97.1 | 96.8 | 0.3 |" in report
    assert "told the target (its best detection centred on the object) | 60.0 |" in report
    assert "Table II" in report and "96.4" in report
    metrics["detection"] = {"turns": 4, "opening_check": {"weight": 0.0, "finger_margin": 3, "jaw_share": 0.5}}
    assert "Both detectors: 4 quarter-turn looks a view; no opening check." in render_report(metrics, "s", "rgb")


def test_runs_are_dirty_only_when_code_or_settings_changed(tmp_path):
    def git(*args):
        subprocess.run(["git", "-c", "user.email=t@t", "-c", "user.name=t", *args], cwd=tmp_path, check=True)

    (tmp_path / "metrics").mkdir()
    (tmp_path / "metrics/train.json").write_text("{}")
    (tmp_path / "params.yaml").write_text("lr: 1\n")
    git("init", "-q")
    git("add", "-A")
    git("commit", "-qm", "first")
    clean = git_commit(tmp_path)
    assert len(clean) == 40
    (tmp_path / "metrics/train.json").write_text('{"accuracy": 1}')  # a stage's own output
    assert git_commit(tmp_path) == clean
    (tmp_path / "params.yaml").write_text("lr: 2\n")
    assert git_commit(tmp_path) == clean + "-dirty"
