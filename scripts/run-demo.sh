#!/usr/bin/env bash
# The main job, the README's first command: installs what a render needs
# (not the test tools), builds `lgtsim` and the Python module only, installs
# the Python package, fetches the Motorcycle scene and renders the paper's
# prescriptions into out/ with their timings. Each step prints its time; the
# apt, pip and compiler output goes to build/setup.log, shown on a failure.
set -euo pipefail
cd "$(dirname "$0")/.."
B=${BUILD_DIR:-build}
mkdir -p "$B" out
export SETUP_LOG=$PWD/$B/setup.log
: >"$SETUP_LOG"
source scripts/steps.sh
t0=$SECONDS
step "installing the Debian and Python packages lgtsim builds on" bash scripts/install-deps.sh
step "building lgtsim and the Python module (about 10 minutes on 2 cores)" bash scripts/build.sh
step "installing the Python package lgtsim for python3" bash scripts/install-python.sh
step "fetching the Motorcycle scene into data/motorcycle" python3 scripts/fetch_motorcycle.py data/motorcycle
L=$B/app/lgtsim
S="--scene data/motorcycle --depth-scale 0.4"   # 0.50 to 1.19 D, the paper's range
echo "==> rendering the paper's prescriptions into out/"
echo "--- myope 0.5 D, relaxed (focused at 2 m: the background is sharp)"
$L -q render $S --sphere 0.5 --pupil 4 -o out/myope_relaxed.png --save-planes out/planes.png
echo "--- myope 0.5 D accommodating to 0.85 m (the motorcycle's front is sharp)"
$L -q render $S --sphere 0.5 --focus 0.85 -o out/myope_near.png
echo "--- hyperope -0.3 D, relaxed (near objects blurrier than far ones)"
$L -q render $S --sphere -0.3 -o out/hyperope.png
echo "--- astigmatism S = 1, C = 3, axis 20 (blur strongest along 110 degrees)"
$L -q render $S --sphere 1 --cylinder 3 --axis 20 -o out/astigmatic.png
echo "--- the paper's timing case: S = 3 D, 14 planes, its tree gather with 317 rays, full depth range"
$L -q render --scene data/motorcycle --sphere 3 --gather tree -o out/myope3_tree.png --stats | grep -E "^(gather|rays|build_ms|gather_ms) " | paste -sd' '
echo "--- the same eye with the default gather (the footprint gather: fewer rays, the same kernel)"
$L -q render --scene data/motorcycle --sphere 3 -o out/myope3.png --stats | grep -E "^(gather|rays|build_ms|gather_ms) " | paste -sd' '
echo "--- point spread functions (f = 995 px, pupil 4 mm)"
$L -q psf --diopters 0.5 --sphere 3 --focal-px 995 -o out/psf_S3_at_0.5D.png
$L -q psf --diopters 1 --sphere 1 --cylinder 3 --axis 20 --focal-px 995 -o out/psf_S1_C3_x20_at_1D.png
echo "--- the relaxed myope again, from Python (lgtsim.Renderer: the scene's planes built once)"
python3 - <<'PY'
import lgtsim
scene = lgtsim.load_scene("data/motorcycle", depth_scale=0.4)
r = lgtsim.Renderer(scene)
lgtsim.write_image("out/myope_relaxed_python.png", r.render(lgtsim.Eye(sphere=0.5, pupil=4)))
print(f"python: build {r.stats['build_ms']:.1f} ms, gather {r.stats['gather_ms']:.1f} ms -> out/myope_relaxed_python.png")
PY
echo "--- the README's figure: the scene as it is, a -2 D myope, an astigmat (0.00 -2.00 x 180)"
python3 scripts/before_after.py data/motorcycle out/before_after.png
cat <<EOT
==> done in $((SECONDS - t0)) s. Built:
    $L                    the command line (lgtsim --help, lgtsim render --help)
    $(cd / && python3 -c "import lgtsim, os; print(os.path.dirname(lgtsim.__file__))")   the Python package (import lgtsim)
    out/                            the renders above, each with its sidecar OUT.json; out/before_after.png
Next:
    $L render $S --rx "-2 -1 x 180" -o out/rx.png
    $L animate $S --age 20 --accommodation-sweep -o out/sweep.mp4
    $L view $S                      # the interactive viewer, in a browser
    bash scripts/run-tests.sh       # the test tools, the tests' build and every test
EOT
