#!/usr/bin/env bash
# Installs the Python package lgtsim for python3 from the build folder
# ${BUILD_DIR:-build} (pip runs only the module's install step: build.sh has
# built it), and prints where it went.
set -euo pipefail
cd "$(dirname "$0")/.."
B=${BUILD_DIR:-build}
# The generator must match the folder's (scikit-build-core would pick Ninja when it has it).
PIP_INSTALL=(env CMAKE_GENERATOR="Unix Makefiles" python3 -m pip install --quiet --root-user-action=ignore
  --disable-pip-version-check --no-build-isolation --no-deps -C build-dir="$B"
  -C cmake.define.CMAKE_MAKE_PROGRAM="$(command -v make)" .)
"${PIP_INSTALL[@]}" 2>/dev/null || "${PIP_INSTALL[@]}" --break-system-packages
(cd / && python3 -c "import lgtsim; print('lgtsim', lgtsim.__version__, 'Python package installed:', lgtsim.__file__)")
