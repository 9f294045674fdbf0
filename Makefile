# `make run`: set up .venv if missing, install, run the default 200-attempt protocol (the shipped GG-CNN on
# household30) and print its table.
# `make test`: same set-up, then ruff and the test suite.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
export MUJOCO_GL ?= egl

.PHONY: run test install clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

# torch first, pinned to the CPU build that this platform ships, so pip never pulls a CUDA build
$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet torch==2.13.0
	$(BIN)/pip install --quiet -e ".[dev]"
	touch $(STAMP)

install: $(STAMP)

run: $(STAMP)
	$(BIN)/graspsim run --policy ggcnn --robot ec66 --objects household30 --attempts 200 --seed 0 --workers 2 --out runs/default

test: $(STAMP)
	$(BIN)/ruff check graspsim policies tests experiments
	$(BIN)/python -m pytest -q

clean:
	rm -rf runs .pytest_cache .ruff_cache
