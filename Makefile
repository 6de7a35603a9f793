# Two commands on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3.11
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test test-fast lint install clean estimator estimator-real

$(BIN)/python:
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "error: $(PYTHON) not found (Python >= 3.11 is required)" >&2; exit 1; }
	$(PYTHON) -m venv $(VENV)

$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[test]'
	@touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/endomotion demo $(DEMO_ARGS)

test: $(STAMP)
	$(BIN)/python -m pytest $(PYTEST_ARGS)

# The quick subset (under two minutes on 2 cores): everything but the end-to-end tests marked slow.
test-fast: $(STAMP)
	$(BIN)/python -m pytest -m "not slow" $(PYTEST_ARGS)

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks

clean:
	rm -rf demo-run .pytest_cache build src/*.egg-info

# Retrain the shipped estimator checkpoint (src/endomotion/weights/estimator_default.pt) on a CPU, in three stages
# (the shipped file predates the kornia photometric augmentation of pairs: a rerun gives close, not equal, weights):
# stage 1 (preset estimator/default: rho = 32 px, float32, 600 steps, ~34 min on 2 cores), stage 2 (preset
# estimator/finetune: rho = 48 px + camera-motion prior, bf16 autocast, 3000 steps, ~67 min on 2 cores with
# AVX512-BF16), stage 3 (preset estimator/shading: + camera-fixed shading, 3600 steps, ~80 min).
# The inference settings it recommends (meta "inference": autocast, refinement passes) are in the stage-3 preset.
ESTDIR := runs/estimator_default_data
estimator: $(STAMP)
	$(BIN)/endomotion synth $(ESTDIR)/videos --videos 6 --seconds 20 --seed 7000 --size 640x360 --camera still --prefix still
	$(BIN)/endomotion synth $(ESTDIR)/videos --videos 4 --seconds 20 --seed 7100 --size 640x360 --camera still --prefix stilltex --texture ../shared/data/endo_crops_240x320.npy
	$(BIN)/endomotion prepare $(ESTDIR)/videos --out $(ESTDIR)/db --seed 0
	$(BIN)/endomotion train-estimator $(ESTDIR)/db --preset default --out runs/estimator_default
	$(BIN)/endomotion train-estimator $(ESTDIR)/db --preset finetune --set init_weights=runs/estimator_default/estimator.pt --out runs/estimator_default_ft
	$(BIN)/endomotion train-estimator $(ESTDIR)/db --preset shading --set init_weights=runs/estimator_default_ft/estimator.pt --out runs/estimator_default_sh
	mkdir -p src/endomotion/weights && cp runs/estimator_default_sh/estimator.pt src/endomotion/weights/estimator_default.pt

# Fine-tune the shipped estimator on every real surgical image in ../shared/data (endo.mp4, its 20 crops and the
# 53 da Vinci stills; preset estimator/real, docs/estimator.md "Real textures in training"). Does not replace the
# shipped file. ESTIMATOR_REAL_ARGS: e.g. --set 'precision="32"' on a CPU without native bf16.
estimator-real: $(STAMP)
	$(BIN)/endomotion train-estimator --preset real --out runs/estimator_real $(ESTIMATOR_REAL_ARGS)
