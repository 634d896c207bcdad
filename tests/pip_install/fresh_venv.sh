#!/usr/bin/env bash
# `pip install .` of the checkout in a fresh virtual environment, as the
# README's Python section says: python3 -m venv (no system site packages),
# pip's build isolation (pyproject.toml's build requirements come from PyPI,
# so a missing one fails here), then `import lgtsim` from the venv, outside
# the checkout, and a small render through it.
#   fresh_venv.sh SOURCE_DIR WORK_DIR [SCENE_DIR]
# The C++ is compiled once more (the module and the libraries it links); with
# ccache on PATH the compiler goes through it, so a machine that just built
# the checkout pays mostly for the link and the wheel.
set -euo pipefail
SRC=$(realpath "$1"); W=$2; SCENE=${3:-}
rm -rf "$W"; mkdir -p "$W"; W=$(realpath "$W")
python3 -m venv "$W/venv"
PY=$W/venv/bin/python
"$PY" -c "import sys; assert sys.prefix != sys.base_prefix"
if "$PY" -c "import numpy" 2>/dev/null; then echo "fresh_venv: numpy is visible before the install: not a clean venv" >&2; exit 1; fi
export CMAKE_BUILD_PARALLEL_LEVEL=${CMAKE_BUILD_PARALLEL_LEVEL:-2}
command -v ccache >/dev/null && export CMAKE_CXX_COMPILER_LAUNCHER=ccache CMAKE_C_COMPILER_LAUNCHER=ccache
t0=$SECONDS
if ! "$PY" -m pip install --disable-pip-version-check -C build-dir="$W/build" "$SRC" >"$W/pip.log" 2>&1; then
  tail -40 "$W/pip.log" >&2; echo "fresh_venv: pip install failed (log: $W/pip.log)" >&2; exit 1
fi
echo "fresh_venv: pip install . took $((SECONDS - t0)) s"
cd "$W"
"$PY" - "$W/venv" "$SCENE" <<'PY'
import os, sys
import lgtsim, numpy as np
venv, scene = sys.argv[1], sys.argv[2]
assert os.path.realpath(lgtsim.__file__).startswith(os.path.realpath(venv)), lgtsim.__file__
print("fresh_venv: imported lgtsim", lgtsim.__version__, "from", lgtsim.__file__)
if scene:
    s = lgtsim.load_scene(scene, depth_scale=0.4)
    img = lgtsim.Renderer(s).render(lgtsim.Eye(sphere=0.5, pupil=4))
    assert img.dtype == np.float32 and img.shape[2] == 3 and np.isfinite(img).all()
    print("fresh_venv: rendered", img.shape)
PY
