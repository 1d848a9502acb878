# The two commands of the README: `make run` (the main job) and `make test` (the tests).
# Each creates .venv when it is missing and installs skelbench into it (editable).
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
export SKELBENCH_DATA_DIR ?= $(abspath ../shared/meshes)

.PHONY: run test bench gallery venv clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

run: $(STAMP)
	$(BIN)/skelbench -m experiment=fig13
	@echo "The Fig. 13 report is in reports/fig13/report.md"

test: $(STAMP)
	$(BIN)/python -m pytest -q

bench: $(STAMP)
	$(BIN)/python -m benchmarks

gallery: $(STAMP)
	$(BIN)/python experiments/gallery/run.py hydra/launcher=local

clean:
	rm -rf $(VENV) .pytest_cache
