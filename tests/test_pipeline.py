"""The DVC pipeline as users run it: `dvc repro` in a copy of the repository, on tiny parameters."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from conftest import REPO


def run(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    env = os.environ | {
        "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}",
        "DVC_NO_ANALYTICS": "1",
        "MLFLOW_DISABLE_TELEMETRY": "true",
    }
    result = subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True)
    assert result.returncode == 0, f"{' '.join(args)} failed:\n{result.stdout}\n{result.stderr}"
    return result


@pytest.fixture
def project(tmp_path) -> Path:
    """A git + DVC copy of the repository's tracked files, with tiny parameters."""
    copy = tmp_path / "project"
    tracked = subprocess.run(["git", "ls-files"], cwd=REPO, capture_output=True, text=True, check=True).stdout.split()
    for name in tracked:
        if (REPO / name).is_file() and not name.startswith("data/raw/"):
            (copy / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(REPO / name, copy / name)
    (copy / "dvc.lock").unlink(missing_ok=True)
    params = yaml.safe_load((copy / "params.yaml").read_text())
    params["datasets"]["synthetic"].update(images=6, images_per_object=2, backgrounds=2, workers=1)
    (copy / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    run(["git", "init", "-q"], copy)
    run(["git", "add", "-A"], copy)
    run(["git", "-c", "user.email=t@t", "-c", "user.name=t", "commit", "-qm", "copy"], copy)
    return copy


def test_dvc_repro_download_then_nothing_to_do(project):
    run([sys.executable, "-m", "dvc", "repro", "download"], project)
    manifest = json.loads((project / "data/raw/synthetic.manifest.json").read_text())
    assert manifest["samples"] == 6 and manifest["objects"] == 3
    assert (project / "data/raw/synthetic/01/pcd0105r.png").exists()
    second = run([sys.executable, "-m", "dvc", "repro", "download"], project)
    assert "didn't change, skipping" in second.stdout or "up to date" in second.stdout


def test_switching_dataset_is_one_parameter(project, jacquard_root):
    params = yaml.safe_load((project / "params.yaml").read_text())
    params["dataset"] = "jacquard_samples"
    params["datasets"]["jacquard_samples"]["path"] = str(jacquard_root)
    (project / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    run([sys.executable, "-m", "dvc", "repro", "download"], project)
    manifest = json.loads((project / "data/raw/jacquard_samples.manifest.json").read_text())
    assert manifest["format"] == "jacquard" and manifest["samples"] == 28 and manifest["objects"] == 6
