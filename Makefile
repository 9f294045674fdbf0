# `make run`: set up .venv if missing, install, run the default 200-attempt protocol (the shipped GG-CNN on
# household30) and print its table.
# `make test`: same set-up, then ruff and the test suite.
# Both install the versions graspsim's figures were made with (constraints.txt); the command lands in .venv/bin/.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
export MUJOCO_GL ?= egl

CONSTRAINTS := constraints.txt

.PHONY: run test install constraints clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

# torch first, pinned to the CPU build that this platform ships, so pip never pulls a CUDA build
$(STAMP): $(BIN)/python pyproject.toml $(CONSTRAINTS)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -c $(CONSTRAINTS) torch==2.13.0
	$(BIN)/pip install --quiet -c $(CONSTRAINTS) -e ".[dev,ray,onnx,gym,tensorboard]"
	touch $(STAMP)

install: $(STAMP)

run: $(STAMP)
	$(BIN)/graspsim run --policy ggcnn --robot ec66 --objects household30 --attempts 200 --seed 0 --workers 2 --out runs/default

# two test processes (pytest-xdist), each test file whole in one of them (its module fixtures built once): the
# pool and Ray tests each want two cores' worth, and two processes are what CI's two cores hold
test: $(STAMP)
	$(BIN)/ruff check graspsim graspsim_policies tests experiments
	$(BIN)/python -m pytest -q -n 2 --dist loadfile

# after an upgrade meant to move the numbers: write the installed versions as the new constraints
constraints: $(STAMP)
	@{ sed -n '/^#/p' $(CONSTRAINTS); $(BIN)/pip freeze --all --exclude-editable | grep -v -E '^(pip|graspsim)==' \
		| sed -E 's/^(torch==[^+]*)\+.*/\1/' | sort -f; } > $(CONSTRAINTS).new
	mv $(CONSTRAINTS).new $(CONSTRAINTS)

clean:
	rm -rf runs .pytest_cache .ruff_cache
