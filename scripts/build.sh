#!/usr/bin/env bash
# Installs the dependencies and builds lgtsim (Release) into ${BUILD_DIR:-build}.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
cmake -S . -B "${BUILD_DIR:-build}" -DCMAKE_BUILD_TYPE=Release >/dev/null
cmake --build "${BUILD_DIR:-build}" -j"$(nproc)"
