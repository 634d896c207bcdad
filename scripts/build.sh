#!/usr/bin/env bash
# Installs the dependencies, builds lgtsim (Release) into ${BUILD_DIR:-build} and
# installs its Python package (pip, from that build) for python3.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
cmake -S . -B "${BUILD_DIR:-build}" -DCMAKE_BUILD_TYPE=Release -DLGTSIM_PYTHON=ON >/dev/null
cmake --build "${BUILD_DIR:-build}" -j"$(nproc)"
# The Python package, installed for python3 from the same build folder (only
# the module's install step runs: everything is built already).
# The generator must match the folder's (scikit-build-core would pick Ninja when it has it).
PIP_INSTALL=(env CMAKE_GENERATOR="Unix Makefiles" python3 -m pip install --quiet --root-user-action=ignore --no-build-isolation --no-deps -C build-dir="${BUILD_DIR:-build}" -C cmake.define.CMAKE_MAKE_PROGRAM="$(command -v make)" .)
"${PIP_INSTALL[@]}" 2>/dev/null || "${PIP_INSTALL[@]}" --break-system-packages
(cd / && python3 -c "import lgtsim; print('lgtsim', lgtsim.__version__, 'Python package installed:', lgtsim.__file__)")
