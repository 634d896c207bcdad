#!/usr/bin/env bash
# The CLI's start-up: wall time (best of 5) of `lgtsim --version` and
# `lgtsim render --help`, the shared libraries loaded and the dynamic
# loader's own statistics (LD_DEBUG=statistics), and the whole process of a
# 741x500 render against its build + gather time (--stats).
#   reports/startup.sh [LGTSIM ...]   (default build/app/lgtsim; several to compare in one run)
set -euo pipefail
bins=()
for b in "$@"; do bins+=("$(realpath "$b")"); done
cd "$(dirname "$0")/.."
[ ${#bins[@]} -eq 0 ] && bins=("$PWD/build/app/lgtsim")
set -- "${bins[@]}"
SCENE=${SCENE:-data/motorcycle}
best_ms() {  # best wall time of 5 runs of "$@", in ms
  python3 - "$@" <<'PY'
import subprocess, sys, time
best = 1e9
for _ in range(5):
    t = time.perf_counter()
    subprocess.run(sys.argv[1:], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
    best = min(best, time.perf_counter() - t)
print(f"{best * 1000:.0f}")
PY
}
for L in "$@"; do
  echo "## $L"
  echo "- \`--version\`: $(best_ms "$L" --version) ms wall (best of 5)"
  echo "- \`render --help\`: $(best_ms "$L" render --help) ms wall (best of 5)"
  echo "- shared libraries loaded (ldd): $(ldd "$L" | wc -l); the direct ones (NEEDED): $(readelf -d "$L" | grep -c NEEDED)"
  echo "- LD_DEBUG=statistics of \`--version\`:"
  LD_DEBUG=statistics "$L" --version 2>&1 >/dev/null | sed -n 's/^ *[0-9]*: *//p' | grep -E "total startup|relocation|number of" |
    sed 's/^/    /'
  if [ -d "$SCENE" ]; then
    out=$(mktemp -d)
    t=$(python3 -c 'import time; print(time.perf_counter())')
    stats=$("$L" render --scene "$SCENE" --depth-scale 0.4 --sphere 0.5 --stats --no-sidecar -o "$out/r.png" 2>&1)
    t2=$(python3 -c 'import time; print(time.perf_counter())')
    bg=$(echo "$stats" | python3 -c '
import re, sys
t = sys.stdin.read()
b = re.search(r"build_ms ([0-9.]+)", t); g = re.search(r"gather_ms ([0-9.]+)", t)
print(f"{float(b.group(1)) + float(g.group(1)):.0f}" if b and g else "?")')
    echo "- a 741x500 render (sphere 0.5, --depth-scale 0.4): whole process $(python3 -c "print(f'{($t2 - $t) * 1000:.0f}')") ms, of which build + gather $bg ms"
    rm -rf "$out"
  fi
done

# Where the start-up goes: an empty main() linked against the first binary's
# own shared libraries (NEEDED), all of them, and all but the image and video
# stack (OpenImageIO, FFmpeg, OpenCV's imgcodecs and videoio): what a plugin
# loaded on first use would leave at start-up.
L=$1
tmp=$(mktemp -d)
echo 'int main() { return 0; }' >"$tmp/stub.cpp"
all=(); keep=()
for lib in $(readelf -d "$L" | sed -n 's/.*(NEEDED).*\[\(.*\)\]/\1/p'); do
  f=$(ldconfig -p | awk -v l="$lib" '$1 == l {print $NF; exit}')
  [ -n "$f" ] || continue
  all+=("$f")
  case $lib in libOpenImageIO*|libav*|libswscale*|libopencv_imgcodecs*|libopencv_videoio*) ;; *) keep+=("$f") ;; esac
done
g++ "$tmp/stub.cpp" -o "$tmp/stub_all" -Wl,--no-as-needed "${all[@]}"
g++ "$tmp/stub.cpp" -o "$tmp/stub_keep" -Wl,--no-as-needed "${keep[@]}"
for s in stub_all stub_keep; do
  echo "## an empty main() with $([ $s = stub_all ] && echo "all of its libraries" || echo "its libraries but OpenImageIO, FFmpeg, imgcodecs, videoio")"
  echo "- wall: $(best_ms "$tmp/$s") ms (best of 5); shared libraries: $(ldd "$tmp/$s" | wc -l)"
  LD_DEBUG=statistics "$tmp/$s" 2>&1 | sed -n 's/^ *[0-9]*: *//p' |
    grep -E "total startup|time needed for relocation|number of relocations:" | sed 's/^/    /'
done
rm -rf "$tmp"
