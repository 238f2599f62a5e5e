# The two commands of the README's quick start: `make repro` and `make test` (`make test-slow` is CI's second lane).
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
export PATH := $(CURDIR)/$(VENV)/bin:$(PATH)
export DVC_NO_ANALYTICS := 1
export MLFLOW_DISABLE_TELEMETRY := true

BENCH_CLONE := /tmp/maskgd-benchmark-clone

.PHONY: setup repro test test-slow benchmarks

setup: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(PY) || python3.11 -m venv $(VENV) || python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $@

repro: setup
	dvc repro

test: setup
	ruff check src pipelines tests benchmarks docs
	pytest

# The slow lane: the longer end-to-end runs that `make test` leaves out (CI runs both lanes).
test-slow: setup
	pytest -m slow

# The figures of docs/benchmarks.md, each script the one its section names. The data-stage, metric, precision,
# detector-step and inference benchmarks use this checkout (its models after `make repro`); bench_repro.py times
# the default pipeline in a fresh clone of this commit and keeps the clone for the ones that read its models:
# bench_turns.py and bench_opening.py (test-time proposals, quarter turns and the opening check on a world of
# another synthetic seed, about 15 minutes), bench_real_frames.py (which real frames each method misses and
# why, under a minute), bench_finetune.py (its champions fine-tuned on the Jacquard samples against training
# from scratch, about 14 minutes with bf16) and bench_seeds.py (training seeds 1 and 2, about 25 minutes).
# bench_knobs.py retrains one stage with settings given on its command line, so it is run by hand.
benchmarks: repro
	python benchmarks/bench_synthetic.py
	python benchmarks/bench_metric.py
	python benchmarks/bench_augment.py
	python benchmarks/bench_precision.py
	python benchmarks/bench_detector_step.py
	python benchmarks/bench_inference.py
	python benchmarks/bench_predict.py --serve
	python benchmarks/bench_suite.py
	rm -rf $(BENCH_CLONE)
	python benchmarks/bench_repro.py --keep $(BENCH_CLONE)
	rm -rf $(BENCH_CLONE)-world1
	python benchmarks/bench_turns.py --project $(BENCH_CLONE) --world $(BENCH_CLONE)-world1
	python benchmarks/bench_opening.py --project $(BENCH_CLONE) --world $(BENCH_CLONE)-world1
	python benchmarks/bench_real_frames.py $(BENCH_CLONE)
	python benchmarks/bench_finetune.py $(BENCH_CLONE)
	python benchmarks/bench_seeds.py --clone $(BENCH_CLONE)
	rm -rf $(BENCH_CLONE) $(BENCH_CLONE)-world1
