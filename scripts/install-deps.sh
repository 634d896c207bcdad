#!/usr/bin/env bash
# Installs the Debian packages lgtsim builds on (Debian 12), and the Python
# packages its tests and reports use. Safe to run again.
set -euo pipefail
PACKAGES=(
  cmake g++ make pkg-config python3 python3-pip python3-dev
  libembree-dev libopencv-dev libopenimageio-dev openimageio-tools libceres-dev
  libcli11-dev libgtest-dev libtbb-dev libeigen3-dev libbenchmark-dev nlohmann-json3-dev
  libboost-dev libjpeg-dev chromium clang-format
  libavformat-dev libavcodec-dev libswscale-dev libavutil-dev  # animate's MP4 (already there with libopencv-dev)
  libgif-dev  # animate's GIF
)
missing=()
for p in "${PACKAGES[@]}"; do dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p"); done
if [ ${#missing[@]} -gt 0 ]; then
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi
# scikit-image: the reference the SSIM/PSNR tests (tests/validate_test.cpp via
# tests/skimage_metrics.py) compare against; they fail without it. Installed
# for the python3 on PATH, the one the tests run.
if ! python3 -c "import skimage" >/dev/null 2>&1; then
  python3 -m pip install --quiet "scikit-image==0.26.0" ||
    python3 -m pip install --quiet --break-system-packages "scikit-image==0.26.0"
fi
# prysm: the independent wave-optics reference that the higher-order
# aberration and diffraction tests (tests/hoa_test.cpp, diffraction_test.cpp
# via tests/python/prysm_psf.py) and reports/psf_presets.py compare against;
# those tests fail without it.
if ! python3 -c "import prysm" >/dev/null 2>&1; then
  python3 -m pip install --quiet "prysm==0.21.1" ||
    python3 -m pip install --quiet --break-system-packages "prysm==0.21.1"
fi
# Mitsuba 3 (scalar_rgb): the independent thin-lens renderer that
# tests/reference/test_mitsuba_defocus.py checks every method's defocus
# against; that test fails without it.
if ! python3 -c "import mitsuba" >/dev/null 2>&1; then
  python3 -m pip install --quiet "mitsuba==3.9.1" ||
    python3 -m pip install --quiet --break-system-packages "mitsuba==3.9.1"
fi
# The Python package's build (nanobind, scikit-build-core: pyproject.toml) and
# its tests (pytest, numpy) and lgtsim.batch (dask.distributed), for the same python3.
if ! python3 -c "import nanobind, scikit_build_core, pytest, numpy, distributed" >/dev/null 2>&1; then
  PY_PACKAGES=("nanobind>=2.0" "scikit-build-core>=0.10" pytest numpy dask distributed)
  python3 -m pip install --quiet "${PY_PACKAGES[@]}" ||
    python3 -m pip install --quiet --break-system-packages "${PY_PACKAGES[@]}"
fi
# playwright: the viewer's browser test (tests/viewer/test_viewer.py) drives
# Debian's chromium (above) with it; the test fails without it. Playwright's
# own browsers are not downloaded.
if ! python3 -c "import playwright.sync_api" >/dev/null 2>&1; then
  python3 -m pip install --quiet "playwright==1.66.0" ||
    python3 -m pip install --quiet --break-system-packages "playwright==1.66.0"
fi
# tifffile, imageio, OpenCV's wheel, Pillow: the readers that tests/outputs
# reads every output format with (docs/outputs.md says which reads what).
if ! python3 -c "import tifffile, imageio, cv2, PIL" >/dev/null 2>&1; then
  python3 -m pip install --quiet tifffile imageio opencv-python-headless pillow ||
    python3 -m pip install --quiet --break-system-packages tifffile imageio opencv-python-headless pillow
fi
