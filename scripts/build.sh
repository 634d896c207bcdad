#!/usr/bin/env bash
# Builds lgtsim (Release) into ${BUILD_DIR:-build} and installs its Python
# package (pip, from that build) for python3. Dependencies: install-deps.sh.
#   build.sh          the executable `lgtsim` and the Python module only
#                     (LGTSIM_BUILD_TESTS and LGTSIM_BUILD_BENCHMARKS off)
#   build.sh --tests  everything: also the tests and the microbenchmarks
# The compiler's output goes to the caller's log (scripts/steps.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
B=${BUILD_DIR:-build}
if [ "${1:-}" = "--tests" ]; then
  EXTRAS=ON; TARGETS=()
else
  EXTRAS=OFF; TARGETS=(--target lgtsim _lgtsim _lgtsim_stub)
fi
cmake -S . -B "$B" -DCMAKE_BUILD_TYPE=Release -DLGTSIM_PYTHON=ON -DLGTSIM_BUILD_TESTS=$EXTRAS \
  -DLGTSIM_BUILD_BENCHMARKS=$EXTRAS
cmake --build "$B" -j"$(nproc)" "${TARGETS[@]}"
