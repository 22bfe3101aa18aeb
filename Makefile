# FacePersona: every target sets itself up (tools/setup_venv.sh is idempotent and fast when nothing changed).
SHELL := /bin/bash
PY := .venv/bin/python
VERSION := $(shell sed -n 's/^version = "\(.*\)"/\1/p' blender_manifest.toml)
EXTENSION_ZIP := dist/facepersona-$(VERSION)-linux_x64.zip
PYTEST_ARGS ?=

.PHONY: help setup test test-fast test-slow lint format extension demo template train table1 heldout bench expressions lock clean

help:
	@echo "make demo       run the main job on the embedded sample (writes out/demo/)"
	@echo "make test       set up, lint, build the extension, run the default tests (CI runs this)"
	@echo "make test-slow  the slow tests only"
	@echo "make lint       ruff"
	@echo "make extension  build $(EXTENSION_ZIP)"
	@echo "make template   rebuild the template asset from MediaPipe's npm package (needs npm)"
	@echo "make train      train ModelNet + TrackNet from scratch (~65 min on 2 cores), write the ONNX files"
	@echo "make table1     train all five Table 1 rows (~100 min on 2 cores) and print the table"
	@echo "make heldout    Table 1 of out/table1's rows on Cycles renders through the real front end"
	@echo "make bench      run the benchmarks (each prints a table)"
	@echo "make expressions  tracked expressions vs the truth on Cycles renders of unseen faces"

setup:
	@bash tools/setup_venv.sh

lint: setup
	$(PY) -m ruff check .
	$(PY) -m ruff format --check .

format: setup
	$(PY) -m ruff format .
	$(PY) -m ruff check --fix .

extension: setup
	$(PY) tools/build_extension.py --out dist

test: lint extension
	$(PY) -m pytest -m "not slow" $(PYTEST_ARGS)

test-fast: setup
	$(PY) -m pytest -m "not slow and not blender" $(PYTEST_ARGS)

test-slow: setup extension
	$(PY) -m pytest -m slow $(PYTEST_ARGS)

demo: setup
	$(PY) -m ml_backend.cli demo --out out/demo

# The shipped nets, from scratch: a TrackNet warm-up with the template prior (row A's switches),
# then the full model from it (stage 1 to step TRAIN_STAGE1, stage 2 for TRAIN_STAGE2 steps),
# exported to TRAIN_MODELS, then the FaceMesh lift calibration for the new TrackNet (written to
# TRAIN_CALIBRATION; its Workbench renders are kept in out/calib_renders and reused).  ~70 min
# of training on a 2-core CPU in bf16, ~73 min in float32 on an AVX2-only one (warm-up 37 +
# final 36), + ~15-30 min of calibration renders the first time (docs/training.md).
# make table1 trains the five rows in parallel (~2.5 h).
TRAIN_WARM := 2900
TRAIN_STAGE1 := 4050
TRAIN_STAGE2 := 200
TRAIN_MODELS ?= ml_backend/models
TRAIN_CALIBRATION ?= ml_backend/assets/facemesh_lift.npz

train: setup
	nice -n 5 $(PY) -m ml_backend.cli train --ablation A_prior --stage1-steps $(TRAIN_WARM) --stage2-steps 0 \
		--out out/train/warm --no-export --threads 2
	nice -n 5 $(PY) -m ml_backend.cli train --init-from out/train/warm/checkpoint.safetensors \
		--stage1-steps $(TRAIN_STAGE1) --stage2-steps $(TRAIN_STAGE2) --out out/train/final --threads 2 \
		--models $(TRAIN_MODELS)
	$(PY) tools/calibrate_facemesh_lift.py --identities 24 --frames 24 --models $(TRAIN_MODELS) \
		--renders out/calib_renders --out $(TRAIN_CALIBRATION)

table1: setup
	WARM_STEPS=$(TRAIN_WARM) ROW_STEPS=$$(($(TRAIN_STAGE1) - $(TRAIN_WARM))) STAGE2_STEPS=$(TRAIN_STAGE2) \
		tools/train_table1.sh out/table1

# Table 1 on frames from another renderer: 24 new identities x 8 frames rendered by Cycles, run
# through the real front end (FaceMesh landmarks; a twin set with the true landmarks), then every
# row of out/table1 on both, the FaceMesh set through each row's own lift calibration
# (~25 min of Cycles rendering on 2 cores, and ~30 min of Workbench calibration renders the first
# time: they are cached in out/calib_renders).
HELDOUT := out/heldout/cycles_facemesh.npz
heldout: setup
	$(PY) tools/make_heldout_set.py $(HELDOUT) --other-out out/heldout/cycles_truth.npz --engine cycles \
		--identities 24 --frames 8
	tools/calibrate_table1_rows.sh out/table1
	$(PY) -m ml_backend.cli bench table1 --root out/table1 --set $(HELDOUT)
	$(PY) -m ml_backend.cli bench table1 --root out/table1 --set out/heldout/cycles_truth.npz

template: setup
	$(PY) tools/fetch_mediapipe.py
	$(PY) tools/build_template.py

# The speed benchmarks (facepersona bench --help lists every bench, the measurements' too).
SPEED_BENCHES := analyze blender nets render train-step
bench: setup
	@for name in $(SPEED_BENCHES); do echo "== bench $$name"; $(PY) -m ml_backend.cli bench $$name || exit 1; done

# Tracking against the truth: 24 unseen identities x 10 frames rendered by Cycles (~25 min the
# first time; kept in out/expressions), then every row of docs/tracking.md's table (~2 min).
expressions: setup
	$(PY) tools/make_expression_set.py out/expressions --identities 24
	$(PY) -m ml_backend.cli bench expressions --set out/expressions --json out/expressions.json

lock: setup
	{ head -2 requirements.lock; $(PY) -m pip freeze --exclude-editable | grep -v -i '^facepersona'; } > requirements.lock.new
	mv requirements.lock.new requirements.lock

clean:
	rm -rf build/extension dist out .pytest_cache .ruff_cache
