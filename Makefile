PY ?= python3
VENV := .venv
BIN := $(VENV)/bin

.PHONY: demo test install install-all bench clean

$(BIN)/activate:
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip

install: $(BIN)/activate
	$(BIN)/python -m pip install -q -e .

install-all: $(BIN)/activate
	$(BIN)/python -m pip install -q -e ".[all]"

demo: install
	$(BIN)/tvic reproduce --out results/paper --overwrite

test: install-all
	$(BIN)/python -m pytest -q -ra -n auto --maxprocesses 4 --dist loadfile

bench: install
	$(BIN)/python benchmarks/bench_paper2r.py

clean:
	rm -rf $(VENV) results build src/*.egg-info
