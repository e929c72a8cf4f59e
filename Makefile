# Two entry points that work on a fresh machine: `make demo` and `make test`.
# Both are safe to run twice: each step skips what is already done.
SHELL := /bin/bash
VENV := .venv
PY := $(VENV)/bin/python
PIP := $(PY) -m pip
STAMP := $(VENV)/.installed
# chromium: the browser test of `popout edit` (Playwright drives Debian's build).
APT_PACKAGES := libosmesa6 libllvm19 libusb-1.0-0 libegl1 libegl-mesa0 libgl1 chromium
DEMO_DIR ?= demo-data

export ANNY_CACHE_DIR := $(CURDIR)/.cache/anny
export WARP_CACHE_PATH := $(CURDIR)/.cache/warp
# EGL (Mesa llvmpipe) gives pyrender alpha and multisampling on the CPU; osmesa also works.
export PYOPENGL_PLATFORM ?= egl

.PHONY: setup system demo test lint bench clean-demo

system:
	@if ! dpkg -s $(APT_PACKAGES) >/dev/null 2>&1; then \
		apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $(APT_PACKAGES); \
	fi

$(STAMP): pyproject.toml
	test -x $(PY) || python3 -m venv $(VENV)
	$(PIP) install -q --upgrade pip
	# Pinned first: an unpinned torch requirement would pull a multi-GB CUDA build.
	$(PIP) install -q torch==2.13.0
	$(PIP) install -q -e '.[test]'
	# pyrender pins PyOpenGL 3.1.0, which lacks what OSMesa needs; 3.1.10 works.
	$(PIP) install -q --no-deps PyOpenGL==3.1.10
	touch $(STAMP)

setup: system $(STAMP)

demo: setup
	$(VENV)/bin/datagen run workflows/demo.toml --out $(DEMO_DIR)
	$(VENV)/bin/datagen inspect $(DEMO_DIR)/data --picture $(DEMO_DIR)/sample.png
	$(VENV)/bin/datagen preview $(DEMO_DIR)/render --out $(DEMO_DIR)/render-sheet.png
	# Ends as a user would: one held-out render (a test subject the shipped models never saw)
	# deformed with the shipped models in models/.
	$(PY) -m pipelines.image.examples --render $(DEMO_DIR)/render/render --out $(DEMO_DIR)/deform
	$(VENV)/bin/popout deform-image $(DEMO_DIR)/deform/input.png --handles $(DEMO_DIR)/deform/handles.txt \
		--targets $(DEMO_DIR)/deform/targets.txt --out $(DEMO_DIR)/deformed.png --gif $(DEMO_DIR)/deformed.gif \
		--figure $(DEMO_DIR)/demo.png
	@echo "deformed image: $(DEMO_DIR)/deformed.png; its motion: $(DEMO_DIR)/deformed.gif; input, result and reconstruction: $(DEMO_DIR)/demo.png"

test: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/python -m pytest -q

bench: setup
	$(PY) tests/benchmarks/bench_supervise.py
	$(PY) tests/benchmarks/bench_render.py
	$(PY) tests/benchmarks/bench_train.py
	$(PY) tests/benchmarks/bench_bbw.py
	$(PY) tests/benchmarks/bench_encoder.py
	$(PY) tests/benchmarks/bench_engines.py
	$(PY) tests/benchmarks/bench_image.py
	$(PY) tests/benchmarks/bench_edit.py
