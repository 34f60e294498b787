# The project's one task runner: the README's test command and CI (.ci/run) are both `make ci`,
# so what is documented and what is checked cannot drift apart.
#
#   make ci        install the test dependencies into .venv, then every gate and every test
#   make check     the gates and tests without the install (an existing .venv)
#   make fast      the everyday subset: lints, the Rust unit tests, pytest without the tests
#                  marked slow (about a minute on two cores once built: pytest's part
#                  under one, cargo's optimised unit tests about ten seconds)
#   make lint      ruff, rustfmt, clippy with and without the bindings, the stub check, mypy,
#                  the docs
#   make docs      the docs site (mkdocs.yml, docs/) into site/, with warnings as errors
#   make test      cargo test, pytest, then the RLlib tests in their own virtualenv

VENV ?= .venv
BIN := $(VENV)/bin
PYTHON := $(BIN)/python
# The interpreter the virtualenv is made from, found before PATH leads to the virtualenv.
BASE_PYTHON := $(shell command -v python3)

# Every recipe runs as in an activated virtualenv: its console scripts (krang-env, ruff) and
# its python come first on PATH, also for the subprocesses the tests start.
export VIRTUAL_ENV := $(abspath $(VENV))
export PATH := $(abspath $(BIN)):$(PATH)

.PHONY: ci check docs fast install lint test test-rust test-python test-rllib

ci: install check

check: lint test

# uv installs what pip would, with parallel downloads and one cache of unpacked wheels, so that
# the RLlib virtualenv's torch (tests/rllib/run) comes from the cache instead of a second
# download. --reinstall-package rebuilds the extension: uv's cache keys a local project by its
# pyproject.toml alone, and would otherwise reuse a build of older Rust sources.
install:
	$(BASE_PYTHON) -m venv $(VENV)
	$(PYTHON) -m pip install -q --upgrade pip "uv>=0.5"
	$(BIN)/uv pip install -q --python $(PYTHON) --reinstall-package krang-env -e ".[test]"

lint:
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	cargo fmt --check
	cargo clippy -q --all-targets -- -D warnings
	cargo clippy -q --all-targets --features python -- -D warnings
	$(PYTHON) -m mypy.stubtest --mypy-config-file pyproject.toml krang_env._core
	$(PYTHON) -m mypy krang_env
	$(MAKE) docs

# --strict turns every warning into an error, a link between pages that leads nowhere included.
# NO_MKDOCS_2_WARNING silences the theme's notice about MkDocs 2, which is not a finding.
docs:
	NO_MKDOCS_2_WARNING=1 $(BIN)/mkdocs build --strict

test: test-rust test-python test-rllib

# CI builds everything from nothing: there an unoptimised build and its slower tests cost less
# than building every test dependency optimised ([profile.test]). `make fast` runs after an
# edit, where only the crate rebuilds: there the optimised tests win.
test-rust:
	cargo test -q --profile dev

# One pytest worker per core: the tests are independent (each writes under its own tmp_path),
# and the suite is the longest phase of CI.
test-python:
	$(PYTHON) -m pytest -q -n auto

# RLlib pins its own Gymnasium and brings torch: its tests run in a virtualenv of their own.
test-rllib:
	bash tests/rllib/run

fast:
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	cargo fmt --check
	cargo test -q
	$(PYTHON) -m pytest -q -m "not slow"
