#!/usr/bin/env bash
# Regenerates reports/REPORT.md and its figures from a clean clone: builds
# lgtsim, fetches the scene, sets up matplotlib, runs every measurement
# (about 10-15 minutes on 2 cores) and writes the report; the eye presets' PSF gallery comes from reports/psf_presets.py.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-deps.sh
bash scripts/build.sh
bash scripts/install-python.sh
python3 scripts/fetch_motorcycle.py data/motorcycle
python3 -c "import matplotlib" 2>/dev/null || python3 -m pip install --quiet "matplotlib>=3.7"
python3 -c "import prysm" 2>/dev/null || python3 -m pip install --quiet "prysm==0.21.1"
python3 reports/psf_presets.py  # the eye presets' PSF gallery against prysm (make_report.py includes it)
python3 reports/make_report.py "$@"
