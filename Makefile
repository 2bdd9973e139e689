# motionc - two commands on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp

.PHONY: demo test bench fuzz lint samples clean

$(STAMP): pyproject.toml
	@$(PYTHON) -c 'import sys; assert sys.version_info >= (3, 11), "motionc needs Python >= 3.11"'
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	@# the .pyc files a wheel install (pip) or a first run writes; an environment with PYTHONDONTWRITEBYTECODE=1
	@# would otherwise compile motionc's modules on every run (stale ones are recompiled in memory: still correct)
	$(PY) -m compileall -q motionc
	@touch $@

## demo: install, compile the bundled box-lift clip onto the bundled robot, validate it in MuJoCo, print a summary
demo: $(STAMP)
	@mkdir -p outputs
	$(VENV)/bin/motionc compile mocap/box_lift.bvh --robot ruina -o outputs/box_lift.ruina.h5 --force --validate

## test: the whole suite (slow cases included), on TEST_WORKERS processes (pytest-xdist; default: one per core)
TEST_WORKERS ?= auto
test: $(STAMP)
	$(PY) -m pytest -q -n $(TEST_WORKERS) --dist loadgroup

## bench: speed and accuracy benchmarks (medians over repeats), results in outputs/bench/ (installs the bench extra)
bench: $(STAMP)
	$(PY) -m pip install --quiet -e '.[test,bench]'
	@mkdir -p outputs/bench
	$(PY) benchmarks/run.py > outputs/bench/latest.md; status=$$?; cat outputs/bench/latest.md; exit $$status

## fuzz: fuzz the BVH reader, then robot configs and scene files, FUZZ_SECONDS each (default 60); prints executions and findings
FUZZ_SECONDS ?= 60
fuzz: $(STAMP)
	$(PY) tests/fuzz_bvh.py --seconds $(FUZZ_SECONDS); s1=$$?; \
	$(PY) tests/fuzz_config.py --seconds $(FUZZ_SECONDS); s2=$$?; exit $$(( s1 || s2 ))

lint: $(STAMP)
	$(VENV)/bin/ruff check motionc tests benchmarks

## samples: regenerate mocap/*.bvh from motionc.mocapgen
samples: $(STAMP)
	$(VENV)/bin/motionc samples -o mocap --force

clean:
	rm -rf $(VENV) outputs/*.h5 outputs/bench
