#!/usr/bin/env bash
# Builds lgtsim and runs every test (ctest). The tests read the Motorcycle
# scene from ../shared/data/middlebury2014-motorcycle-quarter when it is there,
# else from data/motorcycle, which the ctest fixture fetch_motorcycle fills with
# scripts/fetch_motorcycle.py (CMake options LGTSIM_SHARED_DATA, LGTSIM_SCENE).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/build.sh
ctest --test-dir "${BUILD_DIR:-build}" --output-on-failure -j2
