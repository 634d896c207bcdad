#!/usr/bin/env bash
# The main job: install, build, fetch the Motorcycle scene, and render the
# paper's figure prescriptions into out/ with their timings.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/build.sh
python3 scripts/fetch_motorcycle.py data/motorcycle
L=build/app/lgtsim
S="--scene data/motorcycle --depth-scale 0.4"   # 0.50 to 1.19 D, the paper's range
mkdir -p out
echo "== myope 0.5 D, relaxed (focused at 2 m: the background is sharp)"
$L render $S --sphere 0.5 --pupil 4 -o out/myope_relaxed.png --save-planes out/planes.png --stats
echo "== myope 0.5 D accommodating to 0.85 m (the motorcycle's front is sharp)"
$L render $S --sphere 0.5 --focus 0.85 -o out/myope_near.png
echo "== hyperope -0.3 D, relaxed (near objects blurrier than far ones)"
$L render $S --sphere -0.3 -o out/hyperope.png
echo "== astigmatism S = 1, C = 3, axis 20 (blur strongest along 110 degrees)"
$L render $S --sphere 1 --cylinder 3 --axis 20 -o out/astigmatic.png
echo "== paper's timing case: S = 3 D, 14 planes, 317 rays, full depth range"
$L render --scene data/motorcycle --sphere 3 -o out/myope3.png --stats
echo "== point spread functions (f = 995 px, pupil 4 mm)"
$L psf --diopters 0.5 --sphere 3 --focal-px 995 -o out/psf_S3_at_0.5D.png
$L psf --diopters 1 --sphere 1 --cylinder 3 --axis 20 --focal-px 995 -o out/psf_S1_C3_x20_at_1D.png
echo "== the relaxed myope again, from Python (lgtsim.Renderer: the scene's planes built once)"
python3 - <<'PY'
import lgtsim
scene = lgtsim.load_scene("data/motorcycle", depth_scale=0.4)
r = lgtsim.Renderer(scene)
lgtsim.write_image("out/myope_relaxed_python.png", r.render(lgtsim.Eye(sphere=0.5, pupil=4)))
print(f"python: build {r.stats['build_ms']:.1f} ms, gather {r.stats['gather_ms']:.1f} ms -> out/myope_relaxed_python.png")
PY
echo "outputs in out/"
