# Everything a fresh machine needs (Python 3.11, root, no GPU, package registries only).
# `make demo` runs the main job, `make test` the test suite; both set themselves up
# on first use (about two minutes) and skip the set-up when nothing changed.

PYTHON ?= python3
VENV   ?= .venv
OUT    ?= out/demo
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed

.PHONY: demo test lint setup system-libs wheel-check clean

demo: $(STAMP)
	$(BIN)/ilcrf demo --out $(OUT)

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/python -m pytest -q -n auto --dist loadfile
	.ci/wheel-check

# The built wheel, installed outside the checkout: the variants load and the demo runs.
wheel-check: $(STAMP)
	.ci/wheel-check

lint: $(STAMP)
	$(BIN)/ruff check .

setup: $(STAMP)

# open3d's wheel links against libusb-1.0, which a bare Debian image lacks.
system-libs:
	@if ! ldconfig -p | grep -q 'libusb-1.0.so.0'; then \
		echo "installing libusb-1.0-0 (needed by open3d)"; \
		SUDO=$$( [ "$$(id -u)" -eq 0 ] || echo sudo ); \
		$$SUDO apt-get update -qq && $$SUDO apt-get install -y -qq libusb-1.0-0 >/dev/null; \
	fi

# torch==2.13.0 first: it is the CPU wheel on this disk; letting the dependency
# resolver pick torch would pull a multi-GB CUDA build.
$(STAMP): pyproject.toml | system-libs
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q torch==2.13.0
	$(BIN)/python -m pip install -q -e '.[test]'
	touch $(STAMP)

clean:
	rm -rf $(VENV) out .pytest_cache .ruff_cache
