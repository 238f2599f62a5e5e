# The two commands of the README's quick start: `make repro` and `make test`.
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
export PATH := $(CURDIR)/$(VENV)/bin:$(PATH)
export DVC_NO_ANALYTICS := 1
export MLFLOW_DISABLE_TELEMETRY := true

BENCH_CLONE := /tmp/maskgd-benchmark-clone

.PHONY: setup repro test lint benchmarks

setup: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(PY) || python3.11 -m venv $(VENV) || python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $@

repro: setup
	dvc repro

test: setup
	ruff check src pipelines tests benchmarks
	pytest

# Figures for docs/benchmarks.md. Inference benchmarks use the models of this checkout (after `make repro`);
# bench_repro.py times the whole default pipeline in a fresh clone of the current commit and keeps that clone
# for bench_turns.py, which scores its models' test-time proposals and quarter-turn looks on a world of
# another synthetic seed (about 12 minutes), bench_opening.py, the opening check's settings on that
# world (about 3 minutes), bench_real_frames.py, where and why its models miss on the real frames
# (under a minute), bench_finetune.py, which fine-tunes its champions on the
# Jacquard samples against training from scratch (about 14 minutes), and bench_seeds.py, which trains and
# evaluates it again with training seeds 1 and 2 (about 25 minutes).
benchmarks: repro
	python benchmarks/bench_synthetic.py
	python benchmarks/bench_metric.py
	python benchmarks/bench_augment.py
	python benchmarks/bench_precision.py
	python benchmarks/bench_inference.py
	python benchmarks/bench_predict.py --serve
	rm -rf $(BENCH_CLONE)
	python benchmarks/bench_repro.py --keep $(BENCH_CLONE)
	rm -rf $(BENCH_CLONE)-world1
	python benchmarks/bench_turns.py --project $(BENCH_CLONE) --world $(BENCH_CLONE)-world1
	python benchmarks/bench_opening.py --project $(BENCH_CLONE) --world $(BENCH_CLONE)-world1
	python benchmarks/bench_real_frames.py $(BENCH_CLONE)
	python benchmarks/bench_finetune.py $(BENCH_CLONE)
	python benchmarks/bench_seeds.py --clone $(BENCH_CLONE)
	rm -rf $(BENCH_CLONE) $(BENCH_CLONE)-world1
