# The two commands of the README. Each makes .venv and installs what it needs on a fresh machine.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin

.PHONY: demo test bench install clean

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip

install: $(BIN)/python
	$(BIN)/pip install -q -e .

# the paper's two cases (spheres, then clusters), through the paper's protocol
demo: install
	$(BIN)/taichidem run scenes/case1_spheres.toml
	$(BIN)/taichidem run scenes/case2_clusters.toml
	$(BIN)/taichidem compare outputs/case1_spheres outputs/case2_clusters

test: $(BIN)/python
	$(BIN)/pip install -q -e ".[test]"
	$(BIN)/python -m pytest

bench: install
	$(BIN)/python benchmarks/speed.py

clean:
	rm -rf $(VENV) outputs/*/
