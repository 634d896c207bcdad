#!/usr/bin/env bash
# Installs what lgtsim needs on Debian 12 (as root, or with sudo). Safe to run
# again: it installs only what is missing.
#   install-deps.sh          the build of lgtsim and its Python package, and what
#                            rendering needs (the README's first command)
#   install-deps.sh --tests  also what the tests and reports use: GoogleTest,
#                            Google Benchmark, clang-format, Chromium and the
#                            Python references (scikit-image, prysm, Mitsuba,
#                            Playwright, dask, tifffile, imageio, OpenCV)
set -euo pipefail
PACKAGES=(
  cmake g++ make pkg-config python3 python3-pip python3-dev python3-venv
  libembree-dev libopencv-dev libopenimageio-dev libceres-dev
  libcli11-dev libtbb-dev libeigen3-dev nlohmann-json3-dev libboost-dev libjpeg-dev
  libavformat-dev libavcodec-dev libswscale-dev libavutil-dev  # animate's MP4
  libgif-dev                                                   # animate's GIF
)
# The Python package's build (nanobind, scikit-build-core; numpy: the stubs
# import the package) for the python3 on PATH.
PY_PACKAGES=("nanobind>=2.0" "scikit-build-core>=0.10" numpy)
PY_IMPORTS="nanobind, scikit_build_core, numpy"
if [ "${1:-}" = "--tests" ]; then
  PACKAGES+=(libgtest-dev libbenchmark-dev clang-format chromium openimageio-tools)
  # pytest; scikit-image: the SSIM/PSNR reference (tests/skimage_metrics.py);
  # prysm: the wave-optics reference (tests/hoa_test.cpp, diffraction_test.cpp,
  # reports/psf_presets.py); Mitsuba 3: the thin-lens reference
  # (tests/reference); dask.distributed: lgtsim.batch (tests/python/test_batch.py);
  # Playwright: the viewer's browser test, driving Debian's chromium (its own
  # browsers are not downloaded); tifffile, imageio, OpenCV, Pillow: the readers
  # the output test reads every format with (tests/outputs).
  PY_PACKAGES+=(pytest "scikit-image==0.26.0" "prysm==0.21.1" "mitsuba==3.9.1" dask distributed
                "playwright==1.66.0" tifffile imageio opencv-python-headless pillow)
  PY_IMPORTS+=", pytest, skimage, prysm, mitsuba, distributed, playwright.sync_api, tifffile, imageio, cv2, PIL"
fi
missing=()
for p in "${PACKAGES[@]}"; do dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p"); done
if [ ${#missing[@]} -gt 0 ]; then
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  echo "install-deps: apt-get install ${missing[*]}"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi
if ! python3 -c "import $PY_IMPORTS" >/dev/null 2>&1; then
  echo "install-deps: pip install ${PY_PACKAGES[*]}"
  PIP=(python3 -m pip install --quiet --root-user-action=ignore --disable-pip-version-check)
  "${PIP[@]}" "${PY_PACKAGES[@]}" || "${PIP[@]}" --break-system-packages "${PY_PACKAGES[@]}"
fi
