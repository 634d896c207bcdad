#!/usr/bin/env bash
# Regenerates reports/REPORT.md and its figures from a clean clone: builds
# lgtsim, fetches the scene, sets up matplotlib, runs every measurement
# (about 10-15 minutes on 2 cores) and writes the report.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/build.sh
python3 scripts/fetch_motorcycle.py data/motorcycle
python3 -c "import matplotlib" 2>/dev/null || python3 -m pip install --quiet "matplotlib>=3.7"
python3 reports/make_report.py "$@"
