# Two entry points: `make demo` (main job on built-in defaults) and `make test` (ruff, mypy, pytest).
# Both create/reuse the virtual environment at .venv, installed exactly from requirements/lock.txt.

PYTHON ?= $(shell command -v python3.11 2>/dev/null || command -v python3)
VENV := .venv
PY := $(VENV)/bin/python
UV := $(VENV)/bin/uv
UV_VERSION := 0.13.15
LOCK := requirements/lock.txt
STAMP := $(VENV)/.installed-stamp
# The extras of the tested environment; `make lock` pins all of them together.
LOCK_EXTRAS := dev local openai ray commonroad train
LOCK_FLAGS := $(foreach e,$(LOCK_EXTRAS),--extra $(e)) --python-version 3.11 \
	--python-platform x86_64-unknown-linux-gnu --no-emit-package llm-assist
PYTEST_WORKERS ?= 2

# llama.cpp's default GGML_NATIVE=ON build crashes (SIGSEGV in the AMX matmul kernel) on these
# x86-64 machines; a portable AVX2 build works. The bindings load only libllama and libggml*, so
# the build skips the rest: LLAVA_BUILD=OFF drops the multimodal library (tools/mtmd), and
# requirements/llama_cpp_minimal.cmake drops llama.cpp's "common" library, which
# llama-cpp-python forces on (tests, tools, examples and the server are off already when
# llama.cpp is a subproject). Together they are most of the compile time.
LLAMA_MINIMAL := $(CURDIR)/requirements/llama_cpp_minimal.cmake
LLAMA_CMAKE_ARGS := -DGGML_NATIVE=OFF -DGGML_AVX=ON -DGGML_AVX2=ON -DGGML_FMA=ON -DGGML_F16C=ON \
	-DLLAVA_BUILD=OFF -DCMAKE_PROJECT_llama.cpp_INCLUDE=$(LLAMA_MINIMAL)
LLAMA_VERSION := $(shell sed -n 's/^llama-cpp-python==//p' $(LOCK))
# The built llama-cpp-python wheel is kept outside the repository, in a folder named after the
# version, the flags and the include file, so a second setup on the same machine (any clone)
# reuses it instead of compiling again; a fresh machine builds it once.
WHEEL_CACHE ?= $(or $(XDG_CACHE_HOME),$(HOME)/.cache)/llm-assist/wheels
LLAMA_KEY := $(shell { echo '$(subst $(LLAMA_MINIMAL),,$(LLAMA_CMAKE_ARGS))'; cat $(LLAMA_MINIMAL); } | cksum | cut -d' ' -f1)
LLAMA_WHEELS := $(WHEEL_CACHE)/llama-cpp-python-$(LLAMA_VERSION)-$(LLAMA_KEY)

.PHONY: setup lock llama-wheel system-deps demo test lint typecheck pytest bench clean

$(UV):
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet uv==$(UV_VERSION)

llama-wheel: $(UV)
	@if ls $(LLAMA_WHEELS)/llama_cpp_python-$(LLAMA_VERSION)-*.whl >/dev/null 2>&1; then \
		echo "llama-cpp-python $(LLAMA_VERSION): reusing the wheel in $(LLAMA_WHEELS)"; \
	else \
		echo "llama-cpp-python $(LLAMA_VERSION): building the wheel (a few minutes, once per machine)"; \
		mkdir -p $(LLAMA_WHEELS).tmp && \
		CMAKE_ARGS="$(LLAMA_CMAKE_ARGS)" $(PY) -m pip wheel --quiet --no-deps --no-binary llama-cpp-python \
			--wheel-dir $(LLAMA_WHEELS).tmp llama-cpp-python==$(LLAMA_VERSION) && \
		rm -rf $(LLAMA_WHEELS) && mv $(LLAMA_WHEELS).tmp $(LLAMA_WHEELS); \
	fi

# `uv pip sync` makes .venv exactly the lock (removing anything else), then the project itself
# goes in editable without dependencies; llama-cpp-python may only come from the built wheel.
$(STAMP): pyproject.toml $(LOCK) | $(UV)
	$(MAKE) --no-print-directory llama-wheel
	$(UV) pip sync --quiet --python $(PY) --find-links $(LLAMA_WHEELS) \
		--only-binary llama-cpp-python $(LOCK)
	$(UV) pip install --quiet --python $(PY) --no-deps -e .
	touch $(STAMP)

setup: $(STAMP) system-deps

# Regenerate the lock from pyproject.toml's ranges (needs the package index); existing pins are
# kept where they still fit, `make lock LOCK_ARGS=--upgrade` moves everything to the newest.
lock: $(UV)
	$(UV) pip compile pyproject.toml $(LOCK_FLAGS) $(LOCK_ARGS) -o $(LOCK)

# Headless Chromium checks the HTML report in a test; installed from Debian when we can (root +
# apt). Without it that one test skips, naming the package to install.
system-deps:
	@command -v chromium >/dev/null 2>&1 || { command -v apt-get >/dev/null 2>&1 && [ "$$(id -u)" = 0 ] && \
		(apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null) \
		|| echo "note: chromium not installed; the report browser test will skip"; }

demo: $(STAMP)
	$(VENV)/bin/llm-assist demo

lint: $(STAMP)
	$(VENV)/bin/ruff check src tests benchmarks

typecheck: $(STAMP)
	$(VENV)/bin/mypy

pytest: setup
	$(PY) -m pytest -q -n $(PYTEST_WORKERS) --dist loadfile --durations=25

test: lint typecheck pytest

bench: $(STAMP)
	for f in benchmarks/bench_*.py; do $(PY) $$f || exit 1; done

clean:
	rm -rf $(VENV) build dist src/*.egg-info .pytest_cache .mypy_cache .ruff_cache
