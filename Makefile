# Two commands set up everything on a fresh machine: `make run` and `make test`.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# Pinning torch first keeps pip from pulling multi-GB CUDA wheels to satisfy a
# looser requirement. Where the CPU wheel of this pin is not already on disk (it
# is on the project's build machines), get the CPU build from PyTorch's index:
#   make venv TORCH_PIN="torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu"
# or pick another build with TORCH_PIN (e.g. a CUDA wheel on a GPU machine).
TORCH_PIN ?= torch==2.13.0

.PHONY: run test typecheck bench venv clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet $(TORCH_PIN)
	$(PY) -m pip install --quiet -e ".[dev]"
	touch $(STAMP)

# How long it takes depends on the machine and its load (5.7 to 8.5 min on 2 busy
# cores): the launcher measures it and says so once training is steady.
run: $(STAMP)
	@echo "make run: learner, 2 actors and the evaluator on an 80000-step budget; the expected duration follows once training is steady. Ctrl-C stops (and prints how to resume)."
	$(VENV)/bin/scenaug launch --actors 2 --config sac_saug --steps 80000 --rerun save

test: $(STAMP) typecheck
	$(PY) -m pytest -q

# mypy over the package as installed (scenaug.common = common/, ...), via links.
typecheck: $(STAMP)
	rm -rf build/typecheck && mkdir -p build/typecheck/scenaug
	touch build/typecheck/scenaug/__init__.py
	for d in common actors learner deploy; do ln -s "$(CURDIR)/$$d" build/typecheck/scenaug/$$d; done
	cd build/typecheck && "$(CURDIR)/$(PY)" -m mypy --config-file "$(CURDIR)/pyproject.toml" -p scenaug

bench: $(STAMP)
	$(PY) -m pip install --quiet -e ".[bench]" || echo "bench extra not fully installable; peers will be skipped"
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
