#!/usr/bin/env bash
# Installs the test tools too, builds everything (the tests and benchmarks
# on) and runs every test (ctest). The tests read the Motorcycle scene from
# ../shared/data/middlebury2014-motorcycle-quarter when it is there, else
# from data/motorcycle, which the ctest fixture fetch_motorcycle fills with
# scripts/fetch_motorcycle.py (CMake options LGTSIM_SHARED_DATA, LGTSIM_SCENE).
# The setup's output goes to BUILD_DIR/setup.log (shown on a failure).
set -euo pipefail
cd "$(dirname "$0")/.."
B=${BUILD_DIR:-build}
mkdir -p "$B"
export SETUP_LOG=$PWD/$B/setup.log
: >"$SETUP_LOG"
source scripts/steps.sh
step "installing the Debian and Python packages, the test tools included" bash scripts/install-deps.sh --tests
step "building lgtsim, its Python module, the tests and the benchmarks" bash scripts/build.sh --tests
step "installing the Python package lgtsim for python3" bash scripts/install-python.sh
# The tests labelled `long` (pip_install_fresh_venv: a second compile of the
# module in a fresh venv, 15 minutes or more on 2 cores) only with
# LGTSIM_LONG_TESTS=1: CI stays under 30 minutes.
if [ "${LGTSIM_LONG_TESTS:-0}" = 1 ]; then
  ctest --test-dir "$B" --output-on-failure -j2
else
  ctest --test-dir "$B" --output-on-failure -j2 -LE long
fi
