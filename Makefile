# The two commands of the README. Each makes .venv and installs what it needs on a fresh machine.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin

.PHONY: demo test bench install vulkan clean

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip

install: $(BIN)/python vulkan
	$(BIN)/pip install -q -e .

# Rendering (Taichi GGUI) needs a Vulkan driver. Without a GPU, Mesa's lavapipe gives one on the CPU:
# installed here when no Vulkan driver is registered (needs root or sudo and apt-get; otherwise a
# note, and runs with rendering on stop at start with a one-line error saying the same).
vulkan:
	@if ls /usr/share/vulkan/icd.d/*.json >/dev/null 2>&1 || ls /etc/vulkan/icd.d/*.json >/dev/null 2>&1; then :; \
	elif command -v apt-get >/dev/null && [ "$$(id -u)" = 0 ]; then \
	  echo "installing Mesa's Vulkan driver (mesa-vulkan-drivers) for offscreen rendering"; \
	  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq mesa-vulkan-drivers >/dev/null) \
	  || echo "note: installing mesa-vulkan-drivers failed: rendering is unavailable, the rest works"; \
	elif command -v apt-get >/dev/null && command -v sudo >/dev/null; then \
	  (sudo -n apt-get update -qq && sudo -n DEBIAN_FRONTEND=noninteractive apt-get install -y -qq mesa-vulkan-drivers >/dev/null) \
	  || echo "note: installing mesa-vulkan-drivers failed: rendering is unavailable, the rest works"; \
	else echo "note: no Vulkan driver and no apt-get: rendering is unavailable (install a Vulkan driver)"; fi

# the paper's two cases (spheres, then clusters), through the paper's protocol (each run replaces the last: --overwrite)
demo: install
	$(BIN)/taichidem run scenes/case1_spheres.toml --overwrite
	$(BIN)/taichidem run scenes/case2_clusters.toml --overwrite
	$(BIN)/taichidem compare outputs/case1_spheres outputs/case2_clusters

test: $(BIN)/python vulkan
	$(BIN)/pip install -q -e ".[test]"
	$(BIN)/ruff check taichidem tests benchmarks scenes
	$(BIN)/python -m pytest

bench: install
	$(BIN)/python benchmarks/speed.py

clean:
	rm -rf $(VENV) outputs/*/
