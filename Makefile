# DriveGuard: every user-facing target first makes sure the environment exists.
# `make setup` builds it (a .venv from pyproject.toml, plus system libraries for headless
# rendering) and nothing else; it is quick when nothing changed.

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
PYOPENGL := 3.1.10

TOWNS ?= 5
SEED  ?= 0
# town styles cycled over the towns (default: the five SUMO styles); e.g.
# STYLES="downtown radial suburb boulevard oldtown motorway roundabout" with TOWNS=7
STYLES ?=
STYLE_ARGS := $(foreach s,$(STYLES),--style $(s))
DATA  ?= data/cl
RUN   ?= runs/stae-ssim-mse
SEG_RUN ?= runs/segnet
DETECT_RUN ?= runs/detector
RESULTS ?= results
# extra arguments, e.g. TRAIN_ARGS="--epochs 200 --schedule paper" for the paper's recipe
TRAIN_ARGS ?=
SEG_ARGS ?=
# epochs of each of make paper's six restorers (make train: driveguard train's default)
PAPER_EPOCHS ?= 10
# the classic filters of make paper's evaluations: the paper's Table 2 has these two
# (make eval compares all four: PAPER_FILTERS="median bilateral nlm nlm-multi" does too)
PAPER_FILTERS ?= median bilateral
# test processes for make test: one per core
TEST_WORKERS ?= auto

.DEFAULT_GOAL := help
.PHONY: help setup system-deps browser-deps towns dataset train eval paper view bench test test-all lint clean distclean

help:
	@echo "make dataset TOWNS=5   build the CL dataset into $(DATA): towns, episodes, splits; then check it"
	@echo "                       (STYLES=\"... motorway roundabout\" adds highway-env scenes)"
	@echo "make view              an H.264 MP4 per episode and an HTML page: $(DATA)/view/index.html"
	@echo "make towns TOWNS=5     build only the SUMO towns into $(DATA)/towns"
	@echo "make test              run the test suite (sets itself up)"
	@echo "make test-all          the test suite including slow tests"
	@echo "make lint              ruff, and the import contracts (lint-imports)"
	@echo "make bench             frames per second of sim + render at 512x256 and 1024x512"
	@echo "make train             train STAE (SSIM-MSE) on $(DATA) into $(RUN); 20-30 min on 2 cores"
	@echo "make eval              segmentation model and attack detector (if missing), then every method on the test town -> $(RESULTS)"
	@echo "make paper             the paper's 5 configurations + STAE under strong attacks + segmentation"
	@echo "                       + evaluation under both profiles (resumable)"
	@echo "make setup             build the environment only"

setup: $(STAMP) system-deps

# Rebuilt only when pyproject.toml changes.
$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	@# pyrender pins PyOpenGL 3.1.0, which cannot drive OSMesa (the software fallback);
	@# 3.1.10 runs both EGL and OSMesa. A separate step, as pip cannot resolve it in one.
	@# (pip then warns of the pin; the warning is harmless and hidden, a failure is not)
	$(BIN)/python -m pip install --quiet "PyOpenGL==$(PYOPENGL)" 2>/dev/null \
	  || $(BIN)/python -m pip install "PyOpenGL==$(PYOPENGL)"
	@touch $(STAMP)

system-deps:
	@bash tools/system-deps.sh

towns: setup
	$(BIN)/simdata towns --towns $(TOWNS) --seed $(SEED) --out $(DATA)/towns $(STYLE_ARGS)

dataset: setup
	$(BIN)/simdata generate --towns $(TOWNS) --seed $(SEED) --out $(DATA) $(STYLE_ARGS)
	$(BIN)/simdata check $(DATA) -q

view: setup
	$(BIN)/simdata view $(DATA)

# The paper's five restorer configurations under the `paper` attacks, STAE again under
# `strong`, the segmentation model, then one evaluation per profile. Every step resumes,
# so an interrupted `make paper` continues where it stopped.
PAPER_RUNS := ae:mse:paper scae:mse:paper scae:ssim:paper scae:ssim-mse:paper stae:ssim-mse:paper \
  stae:ssim-mse:strong
paper: setup
	@echo "make paper: 6 restorers of $(PAPER_EPOCHS) epochs, the segmentation model and two evaluations"
	@for spec in $(PAPER_RUNS); do \
	  model=$${spec%%:*}; rest=$${spec#*:}; loss=$${rest%%:*}; attacks=$${rest#*:}; \
	  run=runs/paper/$$model-$$loss$$(test $$attacks = paper || echo -$$attacks); \
	  $(BIN)/driveguard train --data $(DATA) --model $$model --loss $$loss --attacks $$attacks --out $$run -q \
	    --epochs $(PAPER_EPOCHS) $(TRAIN_ARGS) $$(test -f $$run/last.pt && echo --resume) || exit 1; \
	done
	$(BIN)/driveguard train-seg --data $(DATA) --out $(SEG_RUN) -q $(SEG_ARGS) \
	  $(if $(wildcard $(SEG_RUN)/last.pt),--resume,)
	$(BIN)/driveguard eval --data $(DATA) --seg $(SEG_RUN) --out $(RESULTS)/paper --filters $(PAPER_FILTERS) \
	  --runs runs/paper/ae-mse runs/paper/scae-mse runs/paper/scae-ssim runs/paper/scae-ssim-mse \
	  runs/paper/stae-ssim-mse
	$(BIN)/driveguard eval --data $(DATA) --seg $(SEG_RUN) --out $(RESULTS)/paper-strong --filters $(PAPER_FILTERS) \
	  --runs runs/paper/stae-ssim-mse-strong

bench: setup
	$(BIN)/simdata bench --size 512x256 --frames 100
	$(BIN)/simdata bench --size 512x256 --frames 100 --workers 2
	$(BIN)/simdata bench --size 1024x512 --frames 100
	$(BIN)/driveguard bench --size 512x256
	$(BIN)/driveguard bench --train --data $(DATA)
	$(BIN)/simdata bench --env town --size 256x128 --frames 100
	$(BIN)/simdata bench --env highway3d --size 256x128 --frames 30

# STAE with SSIM-MSE, a chroma term and a relative-chroma term (the colour of dark regions),
# a clean sample's loss counted twice, 20 epochs of crops and a 6-epoch whole-frame finish
# (docs/results.md) on the dataset `make dataset` wrote; reruns continue the run.
train: setup
	$(BIN)/driveguard train --data $(DATA) --model stae --loss ssim-mse --chroma 8 --relative-chroma 1 \
	  --clean-weight 2 --epochs 20 --finish-epochs 6 --out $(RUN) $(TRAIN_ARGS) \
	  $(if $(wildcard $(RUN)/last.pt),--resume,)

# The segmentation model is trained first (a finished run is kept, a cut-short one continued),
# then the attack detector (21-26 minutes on 2 cores of a Xeon without AMX; a run there is kept as it is).
eval: setup
	$(BIN)/driveguard train-seg --data $(DATA) --out $(SEG_RUN) $(SEG_ARGS) $(if $(wildcard $(SEG_RUN)/last.pt),--resume,)
	$(if $(wildcard $(DETECT_RUN)/last.pt),,$(BIN)/driveguard train-detect --data $(DATA) --out $(DETECT_RUN))
	$(BIN)/driveguard eval --data $(DATA) --runs $(RUN) --seg $(SEG_RUN) --detector $(DETECT_RUN) --out $(RESULTS)

# One test process per core (pytest-xdist), each taking whole test files, so a module's
# fixtures are built once; TEST_WORKERS=0 runs the suite in this process.
test: setup
	$(BIN)/python -m pytest -n $(TEST_WORKERS) --dist loadfile

# The slow tests too; the browser test needs Playwright (the [browser] extra) and Chromium.
test-all: setup browser-deps
	$(BIN)/python -m pytest -n $(TEST_WORKERS) --dist loadfile -m ""

browser-deps: setup
	$(BIN)/python -m pip install --quiet -e '.[dev,browser]'
	@bash tools/system-deps.sh browser

lint: setup
	$(BIN)/ruff check simdata driveguard towns tests tools
	$(BIN)/lint-imports --no-cache

clean:
	rm -rf .pytest_cache .ruff_cache build *.egg-info
	find . -name __pycache__ -type d -prune -exec rm -rf {} +

distclean: clean
	rm -rf $(VENV)
