#!/usr/bin/env bash
# Builds lgtsim and runs every test (ctest). The tests read the shared
# Middlebury scene from ../shared/data (LGTSIM_SHARED_DATA overrides).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/build.sh
ctest --test-dir "${BUILD_DIR:-build}" --output-on-failure -j2
