#!/usr/bin/env bash
# Jobs per second of `lgtsim batch` (one process: libraries loaded once, the
# scene read once) against one `lgtsim render` process per job, on the same
# jobs: one scene x JOBS eyes (sphere 0.1 k D), each output an EXR.
#   bash scripts/bench-batch.sh [LGTSIM] [SCENE_DIR] [JOBS] [CROP]
# CROP (X,Y,W,H) renders a window of each frame; empty renders full frames.
# Prints both rates and their ratio (the issue's target: batch >= 3x).
set -euo pipefail
L=$(realpath "${1:-build/app/lgtsim}"); SCENE=$(realpath "${2:-data/motorcycle}"); N=${3:-20}; CROP=${4:-}
W=$(mktemp -d); trap 'rm -rf "$W"' EXIT
python3 - "$W/m.json" "$SCENE" "$N" "$CROP" <<'PY'
import json, sys
path, scene, n, crop = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4]
m = {"output_dir": "out", "scenes": {"moto": {"scene": scene}}, "output": "{scene}_{eye}.exr",
     "eyes": {f"s{k}": {"sphere": round(0.1 * k, 3)} for k in range(n)}}
if crop:
    m["defaults"] = {"crop": crop}
json.dump(m, open(path, "w"), indent=1)
PY
now() { date +%s.%N; }
t0=$(now); "$L" -q batch "$W/m.json"; t1=$(now)
"$L" batch --list "$W/m.json" > "$W/commands.txt"
rm -rf "$W/out"; mkdir "$W/out"
t2=$(now)
while read -r line; do eval "\"\$L\" -q $line"; done < "$W/commands.txt"
t3=$(now)
python3 - "$N" "$t0" "$t1" "$t2" "$t3" "${CROP:-full frame}" <<'PY'
import sys
n = int(sys.argv[1]); t0, t1, t2, t3 = map(float, sys.argv[2:6])
inproc, perproc = n / (t1 - t0), n / (t3 - t2)
print(f"bench-batch: {n} jobs ({sys.argv[6]}): batch {inproc:.2f} jobs/s ({t1 - t0:.2f} s), "
      f"one process per job {perproc:.2f} jobs/s ({t3 - t2:.2f} s): ratio {inproc / perproc:.2f}x")
PY
