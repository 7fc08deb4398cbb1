# Two commands set up everything on a fresh machine: `make run` and `make test`.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# Pinning torch first keeps pip from pulling multi-GB CUDA wheels to satisfy a
# looser requirement. Where the CPU wheel of this pin is not already on disk (it
# is on the project's build machines), get the CPU build from PyTorch's index:
#   make venv TORCH_PIN="torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu"
# or pick another build of the same version with TORCH_PIN (e.g. a CUDA wheel on a
# GPU machine): the lock says torch==$(TORCH_VERSION), which any local build
# (+cpu, +cu128) of that version satisfies.
TORCH_VERSION := 2.13.0
TORCH_PIN ?= torch==$(TORCH_VERSION)
# Nothing floats: `make venv` installs exact versions from these lock files, which
# `make lock` regenerates from pyproject.toml's ranges (never edit them by hand).
LOCK_DIR := requirements
DEV_LOCK := $(LOCK_DIR)/dev.txt
LOCKS := $(DEV_LOCK) $(LOCK_DIR)/bench.txt $(LOCK_DIR)/robot.txt
LOCK_TOOL := build/lock-tool
PIP := $(PY) -m pip install --quiet --no-input
.PHONY: run test test-fast typecheck bench venv lock clean

venv: $(STAMP)

$(STAMP): pyproject.toml $(DEV_LOCK)
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PIP) "$$(grep -o -m1 '^pip==[^ ]*' $(DEV_LOCK))"
	$(PIP) $(TORCH_PIN)
	$(PIP) -r $(DEV_LOCK)
	$(PIP) --no-deps --no-build-isolation -e .
	$(PY) -m pip check
	touch $(STAMP)

# Regenerates every lock from pyproject.toml with pip-compile (itself pinned in
# requirements/lock-tool.txt), for Python 3.11 on Linux x86_64, the project's
# machines. dev.txt is what `make venv` installs (runtime + dev); bench.txt adds
# the bench extra at dev.txt's versions; robot.txt is `scenaug drive`'s own
# set, without torch (README, "On a ROS 2 robot").
lock:
	test -x $(LOCK_TOOL)/bin/python || $(PYTHON) -m venv $(LOCK_TOOL)
	$(LOCK_TOOL)/bin/python -m pip install --quiet --no-input -r $(LOCK_DIR)/lock-tool.txt
	mkdir -p build/lock
	echo "torch==$(TORCH_VERSION)" > build/lock/torch.txt
	printf 'pip\nsetuptools\n' > build/lock/build-tools.in
	$(LOCK_TOOL)/bin/python -c 'import tomllib; print("\n".join(tomllib.load(open("pyproject.toml", "rb"))["project"]["optional-dependencies"]["robot"]))' > build/lock/robot.in
	$(LOCK_TOOL)/bin/pip-compile $(COMPILE) -c build/lock/torch.txt --extra dev -o $(DEV_LOCK) build/lock/build-tools.in pyproject.toml
	$(STRIP_LOCAL_LABEL) $(DEV_LOCK)
	$(LOCK_TOOL)/bin/pip-compile $(COMPILE) -c $(DEV_LOCK) --extra dev --extra bench -o $(LOCK_DIR)/bench.txt build/lock/build-tools.in pyproject.toml
	$(LOCK_TOOL)/bin/pip-compile $(COMPILE) -c $(DEV_LOCK) -o $(LOCK_DIR)/robot.txt build/lock/robot.in
	$(STRIP_LOCAL_LABEL) $(LOCKS)

# A local build label (torch==2.13.0+cpu) would refuse the CUDA build of the same version.
STRIP_LOCAL_LABEL := sed -i -E 's/^(torch==[0-9.]+)\+[a-z0-9]+/\1/'
COMPILE := --quiet --strip-extras --allow-unsafe --no-emit-index-url --no-emit-find-links --no-emit-trusted-host --annotation-style line

# How long it takes depends on the machine and its load (5.7 to 8.5 min on 2 busy
# cores): the launcher measures it and says so once training is steady.
run: $(STAMP)
	@echo "make run: learner, 2 actors and the evaluator on an 80000-step budget; the expected duration follows once training is steady. Ctrl-C stops (and prints how to resume)."
	$(VENV)/bin/scenaug launch --actors 2 --config sac_saug --steps 80000 --rerun save

# The full suite (what CI runs, .ci/run), on 2 pytest-xdist workers: the integration
# tests (real fleets) one at a time on one worker, every other module on either
# (tests/conftest.py). `make test-fast` is the unit tier alone: everything not marked
# slow (README, "Testing").
XDIST := -n 2 --dist loadgroup
test: $(STAMP) typecheck
	$(PY) -m pytest -q $(XDIST)

test-fast: $(STAMP)
	$(PY) -m pytest -q -m "not slow" $(XDIST)

# mypy and the import layers (import-linter, [tool.importlinter] in pyproject.toml)
# over the package as installed (scenaug.common = common/, ...), via links.
typecheck: $(STAMP)
	rm -rf build/typecheck && mkdir -p build/typecheck/scenaug
	touch build/typecheck/scenaug/__init__.py
	for d in common actors learner deploy; do ln -s "$(CURDIR)/$$d" build/typecheck/scenaug/$$d; done
	cd build/typecheck && "$(CURDIR)/$(PY)" -m mypy --config-file "$(CURDIR)/pyproject.toml" -p scenaug
	cd build/typecheck && PYTHONPATH=. "$(CURDIR)/$(VENV)/bin/lint-imports" --config "$(CURDIR)/pyproject.toml" --no-cache

bench: $(STAMP)
	$(PIP) -r $(LOCK_DIR)/bench.txt || echo "bench extra not fully installable; peers will be skipped"
	$(PY) bench/env.py
	$(PY) bench/learner.py
	$(PY) bench/stacked_update.py
	$(PY) bench/transport.py
	$(PY) bench/scaling.py
	$(PY) bench/monitor.py
	$(PY) bench/fuzz_wire.py --seconds 60
	$(PY) bench/replay_log.py
	$(PY) bench/map_import.py
	$(PY) bench/chaos.py --rounds 20
	@echo "bench/learn.py (training curves, ~20 min) runs separately: $(PY) bench/learn.py"
	@echo "bench/soak.py (the make-run fleet for 60 min after its warm-up) runs separately: $(PY) bench/soak.py"

clean:
	rm -rf $(VENV) build *.egg-info
