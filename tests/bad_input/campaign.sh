#!/usr/bin/env bash
# The bad-input campaign: lgtsim through every subcommand (render, psf, trace,
# bench, compare, chart, capture, table2, calibrate, study, batch, view) with corrupt,
# truncated and huge files, absurd and overflowing numbers, outputs that name
# inputs, unwritable outputs, parameters that would run for hours, a full disk
# (SIGXFSZ) and command-line mistakes. Every case must
#   - exit with its documented status (lgtsim --help): 2 for a usage error
#     (case_), 3 for an input file's fault (input_), 4 for a failed write
#     (the full disk); no crash: no signal; no sanitizer report,
#   - print a "lgtsim: " message that contains the case's expected text,
#   - finish within the time limit (no hang),
#   - leave every file in the input and output folders byte-identical, and
#     no new file (no partial output, no temporary file left behind).
# ctest runs it (bad_input_campaign_1of2, _2of2) on the release build and, in CI, on the
# ASan+UBSan build.
#   campaign.sh LGTSIM_BINARY SCENE_DIR WORK_DIR [--list]
# CAMPAIGN_SHARD=K/N runs only the cases whose number is K modulo N (1-based),
# each shard in its own WORK_DIR, so ctest runs the shards side by side.
# CAMPAIGN_ONLY=REGEX runs only the case_ cases whose expected text or
# arguments match (while editing a few).
set -uo pipefail
L=$(realpath "$1"); SCENE=$(realpath "$2"); W=$3
LIMIT=${CAMPAIGN_TIMEOUT:-60}   # seconds per case
rm -rf "$W"; mkdir -p "$W/in" "$W/out"; W=$(realpath "$W")
I=$W/in; O=$W/out
export ASAN_OPTIONS=${ASAN_OPTIONS:-abort_on_error=0:detect_leaks=1}
# The one third-party leak (OpenImageIO, tests/lsan.supp) is suppressed here too.
export LSAN_OPTIONS=${LSAN_OPTIONS:-suppressions=$(realpath "$(dirname "$0")/../lsan.supp")}

# ---- inputs -------------------------------------------------------------
mkdir -p "$I/scene"; cp "$SCENE"/{im0.png,disp0.pfm,calib.txt} "$I/scene/"
ln -s "$I/scene/im0.png" "$I/link_im0.png"; ln "$I/scene/disp0.pfm" "$I/hard_disp0.pfm"
mkfifo "$I/fifo"
S="--scene $I/scene"
setup() { "$L" "$@" >/dev/null 2>&1 || { echo "campaign: setup failed: lgtsim $*" >&2; exit 1; }; }
setup render $S --depth-scale 0.4 --crop 300,200,64,48 -o "$I/c.png"
setup render $S --depth-scale 0.4 --crop 300,200,64,48 -o "$I/c.jpg"
setup render $S --depth-scale 0.4 --crop 300,200,64,48 -o "$I/c.exr"
setup render $S --depth-scale 0.4 --crop 300,200,80,48 -o "$I/wide.png"
setup chart -o "$I/chart.png" --width 480 --height 320
setup capture --chart "$I/chart.png" --sphere 1 -o "$I/cap.jpg"
python3 - "$I" <<'EOF'
import os, struct, sys, zlib
d = sys.argv[1]
def pfm(path, w, h, values, header=None):
    with open(path, "wb") as f:
        f.write(header or f"Pf\n{w} {h}\n-1.0\n".encode())
        f.write(struct.pack(f"<{len(values)}f", *values))
def png(path, w, h, bits, channels, body):
    def chunk(t, data):
        return struct.pack(">I", len(data)) + t + data + struct.pack(">I", zlib.crc32(t + data))
    colour = {1: 0, 3: 2}[channels]
    ihdr = struct.pack(">IIBBBBB", w, h, bits, colour, 0, 0, 0)
    with open(path, "wb") as f:
        f.write(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(body)) + chunk(b"IEND", b""))
# depth maps for the 64x48 colour image
pfm(f"{d}/depth_m.pfm", 64, 48, [1.0 + 3.0 * x / 63 for y in range(48) for x in range(64)])
pfm(f"{d}/depth_nan.pfm", 64, 48, [float("nan")] * (64 * 48))
pfm(f"{d}/nan.pfm", 16, 8, [float("nan")] * (16 * 8))
pfm(f"{d}/zeros.pfm", 16, 8, [0.0] * (16 * 8))
pfm(f"{d}/depth_small.pfm", 32, 24, [2.0] * (32 * 24))
rows16 = b"".join(b"\0" + b"".join(struct.pack(">H", 1500 + 40 * x) for x in range(64)) for y in range(48))
png(f"{d}/depth_mm16.png", 64, 48, 16, 1, rows16)
# headers that declare huge sizes over short bodies
pfm(f"{d}/huge.pfm", 0, 0, [0.0] * 16, header=b"Pf\n100000 100000\n-1.0\n")
png(f"{d}/huge.png", 100000, 100000, 8, 3, b"\0" * 64)
png(f"{d}/short.png", 6000, 6000, 8, 3, b"\0" * 64)
exr = open(f"{d}/c.exr", "rb").read()
i = exr.index(b"dataWindow\0box2i\0") + len(b"dataWindow\0box2i\0") + 4
huge = exr[:i] + struct.pack("<iiii", 0, 0, 199999, 199999) + exr[i + 16:]
open(f"{d}/huge.exr", "wb").write(huge)
# truncated files
disp = open(f"{d}/scene/disp0.pfm", "rb").read()
for name, data in [("trunc.pfm", disp[: len(disp) // 2]), ("trunc.jpg", None), ("trunc.png", None)]:
    if data is None:
        src = open(f"{d}/c.{name.split('.')[1]}", "rb").read()
        data = src[: len(src) * 2 // 3]
    open(f"{d}/{name}", "wb").write(data)
src = open(f"{d}/cap.jpg", "rb").read()  # whole, but its scan data garbled (libjpeg: "Corrupt JPEG data")
open(f"{d}/garbled.jpg", "wb").write(src[: len(src) // 2] + b"\x55" * (len(src) // 4) + src[3 * len(src) // 4 :])
open(f"{d}/empty.png", "wb").close()
open(f"{d}/text.png", "w").write("not an image\n")
# scenes with a broken calibration or disparity
for name, edit in [("scene_badcalib", lambda s: s.replace("doffs=31.086", "doffs=abc")),
                   ("scene_nocam", lambda s: s.replace("cam0=", "camX=")),
                   ("scene_truncpfm", None), ("scene_hugepfm", None)]:
    os.makedirs(f"{d}/{name}")
    calib = open(f"{d}/scene/calib.txt").read()
    open(f"{d}/{name}/calib.txt", "w").write(edit(calib) if edit else calib)
    os.link(f"{d}/scene/im0.png", f"{d}/{name}/im0.png")
    src = {"scene_truncpfm": "trunc.pfm", "scene_hugepfm": "huge.pfm"}.get(name, "scene/disp0.pfm")
    open(f"{d}/{name}/disp0.pfm", "wb").write(open(f"{d}/{src}", "rb").read())
os.makedirs(f"{d}/corr")
open(f"{d}/corr/row1.json", "w").write("{ not json")
# keyframes for animate
import json
for name, doc in [("kf_unknown", [{"spere": 1}]), ("kf_range", [{"sphere": 0}, {"frames": 2, "sphere": 1e20}]),
                  ("kf_zero", [{"sphere": 0}, {"frames": 0, "sphere": 1}]),
                  ("kf_huge", [{"sphere": 0}, {"frames": 1e9, "sphere": 1}]),
                  ("kf_noearlier", [{"sphere": 0}, {"frames": 2, "cylinder": 1}]), ("kf_empty", {"keyframes": []})]:
    open(f"{d}/{name}.json", "w").write(json.dumps(doc))
EOF
[ $? -eq 0 ] || { echo "campaign: could not make the inputs" >&2; exit 1; }
# existing outputs that a failed command must leave alone
cp "$I/c.png" "$O/existing.png"; cp "$I/c.exr" "$O/existing.exr"; echo '{"keep": true}' > "$O/existing.json"
mkdir -p "$O/t2"; echo keep > "$O/t2/table2.csv"
# two jobs' outputs that are one file through a symbolic link
ln -s "$O" "$I/outlink"
echo "{\"scenes\": {\"s\": {\"scene\": \"$I/scene\"}}, \"eyes\": {\"e\": {}}, \"jobs\": [
  {\"scene\": \"s\", \"eye\": \"e\", \"name\": \"one\", \"output\": \"$O/same.png\"},
  {\"scene\": \"s\", \"eye\": \"e\", \"name\": \"two\", \"output\": \"$I/outlink/same.png\"}]}" > "$I/same_output.json"
CD="--color $I/c.png --depth $I/depth_m.pfm --focal-px 100"

snapshot() { (cd "$W" && find in out -print0 | sort -z | xargs -0 -I{} sh -c 'if [ -f "{}" ]; then md5sum "{}"; else echo "dir {}"; fi'); }
BASE=$(snapshot)

n=0; failed=0
SHARD_K=${CAMPAIGN_SHARD%/*}; SHARD_N=${CAMPAIGN_SHARD#*/}
[ -z "${CAMPAIGN_SHARD:-}" ] && { SHARD_K=1; SHARD_N=1; }
# skip_: true when case n belongs to another shard.
skip_() { [ $(( (n - 1) % SHARD_N + 1 )) -ne "$SHARD_K" ]; }
# case_ NEEDLE ARGS...: lgtsim ARGS must be refused as described above, as a
# usage error (status 2; WANT=N case_ ... expects status N).
case_() {
  local needle=$1 want=${WANT:-2}; shift
  n=$((n + 1))
  if [ -n "${LIST:-}" ]; then echo "$n: lgtsim $* => $want $needle"; return; fi
  skip_ && return
  [ -n "${CAMPAIGN_ONLY:-}" ] && ! [[ "$needle $*" =~ $CAMPAIGN_ONLY ]] && return
  local rc why=""
  (cd "$O" && exec timeout -s KILL "$LIMIT" "$L" "$@") >"$W/log" 2>&1; rc=$?
  if [ $rc -eq 137 ]; then why="hang (killed after ${LIMIT}s)"
  elif [ $rc -gt 128 ]; then why="crash (signal $((rc - 128)))"
  elif grep -qE "runtime error:|AddressSanitizer|LeakSanitizer|UndefinedBehaviorSanitizer" "$W/log"; then why="sanitizer report"
  elif [ $rc -ne "$want" ]; then why="exit status $rc, not $want"
  elif ! grep -q "^lgtsim: " "$W/log"; then why="no 'lgtsim: ' message"
  elif ! grep -qF -- "$needle" "$W/log"; then why="message lacks '$needle'"
  fi
  local now; now=$(snapshot)
  if [ -z "$why" ] && [ "$now" != "$BASE" ]; then
    why="files changed: $(diff <(echo "$BASE") <(echo "$now") | grep '^[<>]' | head -3 | tr '\n' ' ')"
  fi
  if [ -n "$why" ]; then
    failed=$((failed + 1))
    echo "FAIL $n: lgtsim $*"
    echo "    $why"
    sed 's/^/    | /' "$W/log" | head -8
  fi
  if [ "$now" != "$BASE" ]; then echo "campaign: the folders changed; later cases are unreliable" >&2; exit 1; fi
}
# input_ NEEDLE ARGS...: refused as an input error (status 3).
input_() { WANT=3 case_ "$@"; }
[ "${4:-}" = "--list" ] && LIST=1

# ---- the command line ------------------------------------------------------
case_ "a command is required"
case_ "unknown command 'bogus'" bogus
case_ "unknown option '--bogus'" --bogus
case_ "unknown option or extra argument '--bogus-option'" render $S --bogus-option -o x.png
case_ "unknown option or extra argument 'stray'" render $S stray -o x.png
case_ "--output" render $S
case_ "--sphere" render $S -o x.png --sphere
case_ "is not a number" render $S --sphere abc -o x.png
case_ "render: --crop" render $S -o x.png --crop
case_ "unknown option or extra argument '--bogus'" --quiet render $S -o x.png --bogus
case_ "psf: unknown option or extra argument 'stray'" psf --diopters 1 -o p.png --quiet stray

# ---- render: absurd values, each refused with its range ----------------------
case_ "outside -30..30 D" render $S --sphere 1e20 -o x.png
case_ "outside -30..30 D" render $S --sphere nan -o x.png
case_ "outside -30..30 D" render $S --cylinder 1e20 -o x.png
case_ "outside -30..30 D" render $S --cylinder -31 -o x.png
case_ "outside 0..180 degrees" render $S --axis 181 -o x.png
case_ "outside 0.5..12 mm" render $S --pupil 0 -o x.png
case_ "outside 0.5..12 mm" render $S --pupil 1e300 -o x.png
case_ "outside 0..20 D" render $S --accommodation 1e20 -o x.png
case_ "outside 0..20 D" render $S --accommodation -1 -o x.png
case_ "outside 0.05..1e+09 m" render $S --focus 1e-300 -o x.png
case_ "outside 0.05..1e+09 m" render $S --focus -2 -o x.png
case_ "outside 0..20 D" render $S --amplitude -1 -o x.png
case_ "outside 0..120 years" render $S --age 500 -o x.png
case_ "sphere and cylinder must lie within" render $S --rx "-50 -1 x 20" -o x.png
case_ 'write the axis after an x, as on a prescription: "-2 -1 x 180"' render $S --rx "-2 -1 180" -o x.png
case_ "outside 0.001..1000" render $S --depth-scale 1e-30 -o x.png
case_ "outside 0.001..1000" render $S --depth-scale -1 -o x.png
case_ "outside 1..16" render $S --upscale 0 -o x.png
case_ "outside 1..16" render $S --upscale 1000 -o x.png
case_ "outside 1..255" render $S --planes 0 -o x.png
case_ "outside 1..255" render $S --planes 256 -o x.png
case_ "outside 1..255" render $S --planes 99999999999999999999 -o x.png
case_ "is not a whole number" render $S --planes 2.5 -o x.png
case_ "outside 1..1048576" render $S --rays 0 -o x.png
case_ "outside 1..1048576" render $S --rays -5 -o x.png
case_ "outside 1..1048576" render $S --rays 2147483647 -o x.png
case_ "lies outside the 741x500 image" render $S --crop 1,1,2147483647,2147483647 -o x.png
case_ "lies outside the 741x500 image" render $S --crop 2147483647,0,10,10 -o x.png
case_ "lies outside the 741x500 image" render $S --crop -1,0,10,10 -o x.png
case_ "width and height must be > 0" render $S --crop 0,0,0,10 -o x.png
case_ "expected X,Y,W,H" render $S --crop 1,2,3 -o x.png
case_ "outside 0..1024" render $S --threads -1 -o x.png
case_ "outside 0..1024" render $S --threads 100000 -o x.png
case_ "outside 1..1e+06 px" render $CD --focal-px 0 -o x.png
case_ "outside 0.1..179 degrees" render --color "$I/c.png" --depth "$I/depth_m.pfm" --hfov 180 -o x.png
case_ "exactly one of --focal-px, --hfov" render --color "$I/c.png" --depth "$I/depth_m.pfm" -o x.png

# ---- render: outputs ---------------------------------------------------------
case_ "unknown output extension" render $S -o x.xyz
case_ "does not exist" render $S -o /nonexistent/dir/x.png
case_ "names the input --color" render $CD -o "$I/c.png"
case_ "names the input --depth" render $CD -o "$I/depth_m.pfm"
case_ "names the input --color" render $CD -o "../in/./c.png"
case_ "name the same file" render $S -o x.png --save-planes ./x.png
# work of hours refused up front by the cost budget (view/cost_budget.h)
# 1,048,576 rays x 255 planes: about 90 s of one thread and 3 GB measured, estimated 3.4 GB
case_ "beyond --max-memory 2 GB" render $S --gather tree --rays 1048576 --planes 255 --sphere 3 --pupil 8 --max-memory 2 -o x.png
case_ "the Airy pattern would reach" psf --diopters 100 --sphere -30 --pupil 0.5 --focal-px 1e5 --lca --diffraction -o p.png
case_ "raise --max-seconds" render --color "$I/c.png" --distance 2 --focal-px 10 --diffraction -o x.png
case_ "raise --max-seconds" render $S --lattice 64 --sphere 3 --pupil 8 --threads 1 --max-seconds 10 -o x.png
# 13,149 cells in 20,369 plane groups: 33 s of one thread measured, so the default budget lets it run
case_ "cells (lattice 64) in" render $S --lattice 64 --sphere 30 --pupil 12 --threads 1 --max-seconds 10 -o x.png
case_ "--max-seconds" render $S --max-seconds 0 -o x.png
# worn lenses beyond physical use, prescriptions that are none, inputs that are no files
case_ "spectacle magnification 1/(1 - vF) = 250" render $S --wearing "+83 0 x 0" -o x.png
case_ "spectacle magnification 1/(1 - vF) = 1000" render $S --wearing "+33.3 0 x 0" --vertex-mm 30 -o x.png
case_ "lens powers lie within -30..30 D" render $S --wearing "+40 0 x 0" --vertex-mm 0 -o x.png
case_ "leaves a residual error of 56.3" render $S --sphere 30 --wearing "+20 0 x 0" -o x.png
case_ "--wearing: an empty value" render $S --wearing "" -o x.png
case_ "--wearing: an empty value" render $S --wearing "  " -o x.png
case_ "cannot parse worn lens '1,,0,,0'" render $S --wearing "1,,0,,0" -o x.png
case_ "cannot parse prescription '1,,0,,0'" render $S --rx "1,,0,,0" -o x.png
input_ "not a regular file" render $S --zernike "$I/fifo" -o x.png
input_ "not a regular file" render $S --zernike /dev/zero -o x.png
input_ "not a regular file" psf --diopters 1 --zernike "$I/fifo" -o p.png
input_ "has a non-finite value" compare "$I/nan.pfm" "$I/zeros.pfm"
# the scene folder's own files, by name, through a symbolic and a hard link
case_ "names the input --scene's im0.png" render $S --rays 21 -o "$I/scene/im0.png"
case_ "names the input --scene's disp0.pfm" render $S --rays 21 -o "$I/scene/disp0.pfm"
case_ "names the input --scene's im0.png" render $S --rays 21 -o x.png --save-planes "$I/scene/im0.png"
case_ "names the input --scene's im0.png" render $S --rays 21 -o "$I/link_im0.png"
case_ "names the input --scene's disp0.pfm" render $S --rays 21 --no-sidecar -o "$I/hard_disp0.pfm"
case_ "names the input --scene's im0.png" trace $S --crop 300,200,64,48 -o "$I/scene/im0.png"
case_ "outside -30..30 D" render $S --sphere 1e20 -o existing.png

case_ "cannot write '/nonexistent/x.npy'" render $S -o /nonexistent/x.npy
case_ "unknown output extension" render $S -o x.npz

# ---- sidecars and batch --------------------------------------------------------
input_ "no such file" render --from-sidecar "$I/none.json" -o x.png
input_ "not an lgtsim sidecar" render --from-sidecar "$O/existing.json" -o x.png
case_ "--from-sidecar needs a sidecar JSON file" render -o x.png --from-sidecar
case_ "records a 'render' command, not 'psf'" psf --from-sidecar "$I/c.png.json" -o p.png
case_ "--output" render --from-sidecar "$I/c.png.json"
case_ "outside -30..30 D" render --from-sidecar "$I/c.png.json" --sphere 1e20 -o x.png
input_ "no such file" batch "$I/none.json"
input_ "unknown key \"keep\"" batch "$O/existing.json"
input_ "cannot parse" batch "$I/corr/row1.json"
input_ "the same file as another job's output" batch "$I/same_output.json"

# ---- render: files -----------------------------------------------------------
input_ "does not exist" render --scene /nonexistent -o x.png
input_ "doffs must be a number" render --scene "$I/scene_badcalib" -o x.png
input_ "lacks cam0" render --scene "$I/scene_nocam" -o x.png
input_ "truncated" render --scene "$I/scene_truncpfm" -o x.png
input_ "over the limit" render --scene "$I/scene_hugepfm" -o x.png
input_ "over the limit" render --color "$I/huge.png" --depth "$I/depth_m.pfm" --focal-px 100 -o x.png
input_ "more than a" render --color "$I/short.png" --depth "$I/depth_m.pfm" --focal-px 100 -o x.png
input_ "cannot read '$I/huge.exr'" render --color "$I/huge.exr" --depth "$I/depth_m.pfm" --focal-px 100 -o x.png
input_ "cannot read '$I/huge.exr'" render --color "$I/c.png" --depth "$I/huge.exr" --focal-px 100 -o x.png
input_ "truncated JPEG" render --color "$I/trunc.jpg" --depth "$I/depth_m.pfm" --focal-px 100 -o x.png
input_ "cannot read" render --color "$I/trunc.png" --depth "$I/depth_m.pfm" --focal-px 100 -o x.png
input_ "cannot read" render --color "$I/empty.png" --depth "$I/depth_m.pfm" --focal-px 100 -o x.png
input_ "cannot read" render --color "$I/text.png" --depth "$I/depth_m.pfm" --focal-px 100 -o x.png
input_ "no such file" render --color "$I/none.png" --depth "$I/depth_m.pfm" --focal-px 100 -o x.png
case_ "8-bit samples" render --color "$I/c.png" --depth "$I/c.png" --focal-px 100 -o x.png
case_ "nearer than 0.01 m" render --color "$I/c.png" --depth "$I/depth_m.pfm" --depth-units mm --focal-px 100 -o x.png
case_ "nearer than 0.01 m" render $S --depth-scale 0.001 -o x.png
input_ "no valid depth pixel" render --color "$I/c.png" --depth "$I/depth_nan.pfm" --focal-px 100 -o x.png
case_ "16-bit samples (integers without units)" render --color "$I/c.png" --depth "$I/depth_mm16.png" --focal-px 100 -o x.png
case_ "same value" render --color "$I/c.png" --depth "$I/depth_m.pfm" --depth-kind inverse --depth-anchor 0,0,1 --depth-anchor 0,5,2 --focal-px 100 -o x.png
case_ "lies outside the 64x48 map" render --color "$I/c.png" --depth "$I/depth_m.pfm" --depth-kind inverse --depth-anchor 0,0,1 --depth-anchor 64,5,2 --focal-px 100 -o x.png
case_ "--depth-anchor is given twice" render --color "$I/c.png" --depth "$I/depth_m.pfm" --depth-kind inverse --depth-anchor 0,0,1 --focal-px 100 -o x.png
case_ "expected X,Y,METRES" render --color "$I/c.png" --depth "$I/depth_m.pfm" --depth-kind inverse --depth-anchor 0,0 --depth-anchor 1,1,1 --focal-px 100 -o x.png
case_ "expected A,B" render --color "$I/c.png" --depth "$I/depth_m.pfm" --depth-kind inverse --depth-scale-shift 1,nan --focal-px 100 -o x.png
case_ "scale must be finite and non-zero" render --color "$I/c.png" --depth "$I/depth_m.pfm" --depth-kind inverse --depth-scale-shift 0,1 --focal-px 100 -o x.png
case_ "needs --calib" render --color "$I/c.png" --depth "$I/depth_m.pfm" --depth-kind disparity --focal-px 100 -o x.png
input_ "cannot read Middlebury calibration" render --color "$I/c.png" --depth "$I/depth_m.pfm" --depth-kind disparity --calib "$I/none.txt" -o x.png
case_ "outside 0.001..1e+06 mm" render --color "$I/c.png" --depth "$I/depth_m.pfm" --depth-kind disparity --baseline 0 --focal-px 100 -o x.png
case_ "--depth-units applies to --depth-kind metric only" render --color "$I/c.png" --depth "$I/depth_m.pfm" --depth-kind diopters --depth-units mm --focal-px 100 -o x.png
case_ "--depth-kind" render --color "$I/c.png" --depth "$I/depth_m.pfm" --depth-kind log --focal-px 100 -o x.png
case_ "one of them" render --color "$I/c.png" --depth "$I/depth_m.pfm" --distance 2 --focal-px 100 -o x.png
case_ "outside 0.01..1e+09 m" render --color "$I/c.png" --distance 0 --focal-px 100 -o x.png
case_ "exactly one of --focal-px, --hfov" render --color "$I/c.png" --distance 2 --hfov 60 --ppd 30 -o x.png
case_ "--view-distance and --pixel-pitch go together" render --color "$I/c.png" --distance 2 --view-distance 0.5 -o x.png
case_ "outside 0.01..10000 px/degree" render --color "$I/c.png" --distance 2 --ppd 0 -o x.png
case_ "apply to --color" render $S --depth-kind disparity -o x.png
input_ "differ in size" render --color "$I/c.png" --depth "$I/depth_small.pfm" --focal-px 100 -o x.png
case_ "unknown depth" render $S --invalid-depth error -o x.png

# ---- psf -----------------------------------------------------------------------
case_ "outside -30..30 D" psf --diopters 1 --sphere 1e20 -o p.png
case_ "outside 0.001..100 D" psf --diopters 0 -o p.png
case_ "outside 0.001..100 D" psf --diopters 1e20 -o p.png
case_ "outside 0.01..1e+09 m" psf --distance -1 -o p.png
case_ "exactly one of --diopters and --distance" psf -o p.png
case_ "outside 1..1e+06 px" psf --diopters 1 --focal-px 0 -o p.png
case_ "outside 1..1048576" psf --diopters 1 --rays 2147483647 -o p.png
case_ "outside 1..1048576" psf --diopters 1 --rays 0 -o p.png
case_ "odd" psf --diopters 1 --size 4 -o p.png
case_ "outside 0..8191" psf --diopters 1 --size 100000 -o p.png
case_ "would take about" psf --diopters 100 --sphere -30 --pupil 12 --focal-px 1e6 -o p.png
case_ "unknown output extension" psf --diopters 1 -o p.txt

# ---- trace ---------------------------------------------------------------------
case_ "outside 1..1048576" trace $S --spp 0 -o t.png
case_ "outside 1..1048576" trace $S --spp 2147483647 -o t.png
case_ "would take about" trace $S --spp 1048576 -o t.png
case_ "outside 0..9007199254740991" trace $S --seed -1 -o t.png
case_ "--spp applies to --sampling stratified" trace $S --sampling grid --spp 4 -o t.png
case_ "--method" trace $S --method stream -o t.png
case_ "--sampling" trace $S --sampling random -o t.png
case_ "--reconstruction" trace $S --reconstruction cubic -o t.png
case_ "--plane-merge applies to --reconstruction linear" trace $S --plane-merge 0.125 -o t.png
case_ "--plane-merge" trace $S --reconstruction linear --plane-merge 9 -o t.png
case_ "--plane-merge" trace $S --reconstruction linear --plane-merge nan -o t.png
case_ "--match-spread applies to --reconstruction linear" trace $S --match-spread -o t.png
case_ "--match-spread" trace $S --reconstruction linear --match-spread=maybe -o t.png
case_ "--lattice applies to the footprint gather's model" trace $S --lattice 3 -o t.png
case_ "--lattice must be 1 to 64 cells" trace $S --reconstruction linear --match-spread --lattice 0 -o t.png
case_ "--lattice must be a whole number" trace $S --reconstruction linear --match-spread --lattice 3.5 -o t.png
case_ "outside 1..1048576" trace $S --sampling grid --rays 2147483647 -o t.png
case_ "would take about" trace $S --sampling grid --rays 1000000 -o t.png
case_ "outside -30..30 D" trace $S --sphere 1e20 -o t.png
case_ "names the input --color" trace $CD -o "$I/c.png"
input_ "truncated JPEG" trace --color "$I/trunc.jpg" --depth "$I/depth_m.pfm" --focal-px 100 -o t.png

# ---- compare -------------------------------------------------------------------
case_ "names the input A" compare "$I/c.png" "$I/c.jpg" --json "$I/c.png"
case_ "names the input B" compare "$I/c.png" "$I/c.jpg" --ssim-map "$I/c.jpg"
input_ "no such file" compare "$I/c.png" "$I/none.png"
case_ "differ in size" compare "$I/c.png" "$I/wide.png"
case_ "lies outside" compare "$I/c.png" "$I/c.jpg" --roi 0,0,2147483647,2147483647
case_ "lies outside" compare "$I/c.png" "$I/c.jpg" --roi -5,0,10,10
case_ "expected X,Y,W,H" compare "$I/c.png" "$I/c.jpg" --roi 1,2,3
input_ "truncated JPEG" compare "$I/trunc.jpg" "$I/c.jpg"
input_ "over the limit" compare "$I/huge.png" "$I/c.png"
case_ "does not exist" compare "$I/c.png" "$I/c.jpg" --json /nonexistent/r.json

# ---- chart ---------------------------------------------------------------------
case_ "outside 16..16384" chart -o ch.png --width 0
case_ "outside 16..16384" chart -o ch.png --height 100000
case_ "outside 0.1..100 m" chart -o ch.png --distance 0
case_ "outside 0.1..100 m" chart -o ch.png --distance 1e300
case_ "outside 1..1e+06 px" chart -o ch.png --focal-px 0
case_ "outside 0..1" chart -o ch.png --ink 2
case_ "outside 1..100" chart -o ch.png --letters 0
case_ "outside 0..1000" chart -o ch.png --fiducials-per-row 100000
case_ "outside 0..1000" chart -o ch.png --fiducial-radius -1
case_ "would overwrite the chart" chart -o ch.png --layout ch.png
case_ "unknown output extension" chart -o ch.xyz
case_ "outside 0..9007199254740991" chart -o ch.png --seed -1

# ---- capture -------------------------------------------------------------------
input_ "no such file" capture --chart "$I/none.png" -o cap.jpg
case_ "outside -30..30 D" capture --chart "$I/chart.png" --sphere 1e20 -o cap.jpg
case_ "outside -30..30 D" capture --chart "$I/chart.png" --cylinder -1e20 -o cap.jpg
case_ "outside 0..180 degrees" capture --chart "$I/chart.png" --axis 400 -o cap.jpg
case_ "outside 0..100 mm" capture --chart "$I/chart.png" --vertex-mm -1 -o cap.jpg
case_ "not a number of millimetres" capture --chart "$I/chart.png" --vertex-mm abc -o cap.jpg
case_ "outside 0..1" capture --chart "$I/chart.png" --transmission 2 -o cap.jpg
case_ "outside 0.1..100 m" capture --chart "$I/chart.png" --distance 0 -o cap.jpg
case_ "outside 0.5..100 mm" capture --chart "$I/chart.png" --pupil 0 -o cap.jpg
case_ "outside 0..100" capture --chart "$I/chart.png" --jpeg-quality 101 -o cap.jpg
case_ "outside 0..1" capture --chart "$I/chart.png" --white-level 2 -o cap.jpg
case_ "must name a .jpg" capture --chart "$I/chart.png" -o cap.png
case_ "names the input --chart" capture --chart "$I/cap.jpg" -o "$I/cap.jpg"
input_ "truncated JPEG" capture --chart "$I/trunc.jpg" -o cap.jpg
case_ "outside 0..9007199254740991" capture --chart "$I/chart.png" --seed -1 -o cap.jpg

# ---- calibrate -----------------------------------------------------------------
C="--reference $I/cap_reference.jpg --capture $I/cap.jpg --layout $I/chart.json"
input_ "no such file" calibrate --reference "$I/none.jpg" --capture "$I/cap.jpg" --lens "1 0 0" --json r.json
case_ "lens" calibrate $C --lens "abc" --json r.json
case_ "outside" calibrate $C --lens "1e20 0 0" --json r.json
case_ "--vertex-guess" calibrate $C --lens "1 0 0" --vertex-guess 0 --json r.json
case_ "--center wants X,Y" calibrate $C --lens "1 0 0" --center abc --json r.json
case_ "names the input --capture" calibrate $C --lens "1 0 0" --json "$I/cap.jpg"
input_ "truncated JPEG" calibrate --reference "$I/trunc.jpg" --capture "$I/cap.jpg" --lens "1 0 0" --json r.json
case_ "--jpeg-systematics" calibrate $C --lens "1 0 0" --jpeg-systematics maybe --json r.json
input_ "Corrupt JPEG data" calibrate --reference "$I/garbled.jpg" --capture "$I/cap.jpg" --lens "1 0 0" --json r.json

# ---- animate -------------------------------------------------------------------
A="animate $S --depth-scale 0.4 --crop 300,200,64,48"
case_ "give one path" $A -o v.mp4
case_ "give one path" $A --pupil-change 2:6 --accommodation-sweep --amplitude 4 -o v.mp4
case_ "--pupil-change wants FROM:TO" $A --pupil-change 3 -o v.mp4
case_ "--pupil-change: 40 mm is outside" $A --pupil-change 2:40 -o v.mp4
case_ "leave out --pupil" $A --pupil-change 2:6 --pupil 3 -o v.mp4
case_ "--focus-pull wants X1,Y1:X2,Y2" $A --focus-pull 10,10 -o v.gif
case_ "lies outside the 741x500 image" $A --focus-pull 10,10:100000,5 -o v.gif
case_ "give --amplitude D or --age" $A --accommodation-sweep -o v.gif
case_ "leave out --focus" $A --accommodation-sweep --age 30 --focus 1 -o v.gif
case_ "outside 1..7200" $A --pupil-change 2:6 --frames 0 -o v.mp4
case_ "--quality: 0 is outside 1..100" $A --pupil-change 2:6 --quality 0 -o v.mp4
case_ "--quality: 101 is outside 1..100" $A --pupil-change 2:6 --quality 101 -o v.mp4
case_ "outside 1..7200" $A --pupil-change 2:6 --frames 99999999999 -o v.mp4
case_ "outside 1..100 fps" $A --pupil-change 2:6 --fps 0 -o v.mp4
case_ "unknown output extension '.avi'" $A --pupil-change 2:6 -o v.avi
case_ "unknown output extension" $A --pupil-change 2:6 -o existing.png
case_ "is not an empty folder" $A --pupil-change 2:6 -o t2/
case_ "does not exist" $A --pupil-change 2:6 -o nowhere/v.mp4
input_ "as JSON" $A --keyframes "$I/corr/row1.json" -o v.mp4
input_ "no such file" $A --keyframes "$I/none.json" -o v.mp4
input_ "unknown key 'spere'" $A --keyframes "$I/kf_unknown.json" -o v.mp4
input_ "keyframe 2: --sphere" $A --keyframes "$I/kf_range.json" -o v.mp4
input_ "whole number of frames" $A --keyframes "$I/kf_zero.json" -o v.mp4
input_ "whole number of frames" $A --keyframes "$I/kf_huge.json" -o v.gif
input_ "no earlier value" $A --keyframes "$I/kf_noearlier.json" -o v.gif
input_ "at least one" $A --keyframes "$I/kf_empty.json" -o frames/
case_ "leave out --frames" $A --keyframes "$I/kf_range.json" --frames 3 -o v.mp4
case_ "outside -30..30 D" $A --pupil-change 2:6 --sphere 1e20 -o v.mp4

# ---- table2 --------------------------------------------------------------------
input_ "--corrections '/nonexistent'" table2 --out t2 --corrections /nonexistent
input_ "row1.json" table2 --out t2 --corrections "$I/corr"
case_ "outside 0..1048576" table2 --out t2 --rays -1
case_ "--row 1 is given twice" table2 --out t2 --row 1 --row 1
case_ "--row" table2 --out t2 --row 6
case_ "is not a folder" table2 --out "$O/existing.json"
input_ "--photos" table2 --out t2 --photos /nonexistent
case_ "give both --reference and --capture" table2 --out t2 --row 1 --reference "$I/cap_reference.jpg"
case_ "outside 16..16384" table2 --out t2 --width 0
case_ "outside 0.1..100 m" table2 --out t2 --distance 0
case_ "outside 0..100 mm" table2 --out t2 --vertex-mm -1
case_ "outside 0..9007199254740991" table2 --out t2 --seed -1
input_ "no such file" table2 --out t2 --layout /nonexistent.json

# ---- bench and study -------------------------------------------------------------
case_ "outside -30..30 D" bench $S --sphere 1e20
case_ "outside 1..4" bench $S --sizes 9
case_ "outside 1..1000" bench $S --runs 0
case_ "outside 1..1048576" bench $S --max-spp 0
case_ "outside 1..1048576" bench $S --reference-spp 2147483647
case_ "would take about" bench $S --max-spp 1000000
case_ "names the input" bench $S --json "$I/scene/calib.txt"
case_ "outside -30..30 D" study $S --sphere 1e20 --out st
case_ "outside 1..1048576" study $S --reference-spp 0 --out st
case_ "outside 1..578" study $S --dense-radius 100000 --out st
case_ "lies outside" study $S --window 0,0,2147483647,10 --out st

# ---- a full disk: writes fail with EFBIG (SIGXFSZ ignored), nothing is left ----
ulimit_case() {
  local needle=$1; shift
  (ulimit -f 4; failed=0; WANT=4 case_ "$needle" "$@"; exit $failed)
  local f=$?; failed=$((failed + f)); n=$((n + 1))
}
if [ -z "${LIST:-}" ]; then
  ulimit_case "cannot write" render $S --depth-scale 0.4 --rays 21 -o big.exr
  ulimit_case "cannot write" render $S --depth-scale 0.4 --rays 21 -o existing.exr
  ulimit_case "cannot write" compare "$I/c.png" "$I/c.jpg" --ssim-map big.exr --json r.json
  # Every format and writer: no codec writes the disk itself (a truncated PNG
  # once exited 0; libjpeg's exit(1) once left its temporary).
  for ext in png jpg tif exr pfm npy; do
    ulimit_case "File too large" render $S --depth-scale 0.4 --rays 21 --no-sidecar -o "big.$ext"
  done
  ulimit_case "File too large" render $S --depth-scale 0.4 --rays 21 -o side.png
  # the small plane map is written, the output is not: neither stays
  ulimit_case "File too large" render $S --depth-scale 0.4 --rays 21 --crop 300,200,64,48 --no-sidecar \
    --save-planes planes.png -o big.exr
  ulimit_case "File too large" render $S --depth-scale 0.4 --rays 21 --save-planes planes.png -o big.jpg
  ulimit_case "File too large" trace $S --depth-scale 0.4 --crop 300,200,64,48 --spp 1 --no-sidecar -o t.exr
  # 9.8 KB of EXR, over the 4 KiB limit (at the default f the PSF compresses to 3.8 KB)
  ulimit_case "File too large" psf --diopters 10 --pupil 6 --focal-px 4000 --no-sidecar -o p.exr
  for out in a.gif a.mp4 frames/; do
    ulimit_case "File too large" animate $S --depth-scale 0.4 --frames 2 --pupil-change 2:6 --no-sidecar -o $out
  done
  ulimit_case "File too large" capture --chart "$I/chart.png" --sphere 1 -o cap2.jpg
else
  n=$((n + 20))
fi

# ---- view ----------------------------------------------------------------------
# Refused before serving: the scene, the address, a port another process holds.
input_ "none" view --scene "$I/none" --port 0
case_ "outside 0..65535" view $S --port 70000
case_ "outside 0..65535" view $S --port -1
case_ "is not an IP address" view $S --host nowhere.example --port 0
case_ "--gather" view $S --gather magic --port 0
case_ "outside 1..100" view $S --quality 0 --port 0
case_ "--pipeline" view $S --pipeline sometimes --port 0
case_ "--max-clients" view $S --max-clients 0 --port 0
if [ -z "${LIST:-}" ]; then
  exec 3< <(python3 -c "import socket, time
s = socket.socket(); s.bind(('127.0.0.1', 0)); s.listen(); print(s.getsockname()[1], flush=True); time.sleep(600)")
  HOLDER=$!; read -r HELD <&3
else
  HELD=1
fi
case_ "cannot listen on 127.0.0.1:$HELD" view $S --port "$HELD"
[ -n "${HOLDER:-}" ] && kill "$HOLDER" 2>/dev/null

# ---- a signal: SIGINT / SIGTERM end the process and leave no file -------------
# signal_case SIG WHEN ARGS...: lgtsim ARGS (which writes big.exr) gets SIG,
# WHEN = "render": 1 s in, by `timeout -s SIG` (before any output exists);
# WHEN = "write": the moment its hidden temporary .big.tmp<pid>_<n>.exr appears
# (the pid is read from that name). It must end by the signal (status
# 128 + SIG) and leave the folders as they were: no output, no temporary.
signal_case() {
  local sig=$1 when=$2; shift 2
  n=$((n + 1))
  if [ -n "${LIST:-}" ]; then echo "$n: lgtsim $* <- SIG$sig during the $when"; return; fi
  skip_ && return
  local rc why="" watcher="" want=$((128 + $(kill -l "$sig")))
  if [ "$when" = write ]; then
    (cd "$O" && for _ in $(seq $((LIMIT * 50))); do
       t=$(ls -A | grep -m1 -E '^\.big\.tmp[0-9]+(_[0-9]+)?\.exr$') && { t=${t#.big.tmp}; kill -s "$sig" "${t%%[_.]*}"; exit 0; }
       sleep 0.02
     done; exit 1) &
    watcher=$!
    (cd "$O" && exec timeout -s KILL "$LIMIT" "$L" "$@") >"$W/log" 2>&1; rc=$?
    wait "$watcher" || why="the temporary output never appeared"
  else
    (cd "$O" && exec timeout --preserve-status -k "$LIMIT" -s "$sig" 1 "$L" "$@") >"$W/log" 2>&1; rc=$?
  fi
  [ -z "$why" ] && [ "$rc" -ne "$want" ] && why="exit status $rc, not $want (ended by SIG$sig)"
  grep -qE "AddressSanitizer|LeakSanitizer|runtime error:" "$W/log" && why="sanitizer report"
  local now; now=$(snapshot)
  [ -z "$why" ] && [ "$now" != "$BASE" ] && why="files left: $(diff <(echo "$BASE") <(echo "$now") | grep '^[<>]' | head -3 | tr '\n' ' ')"
  if [ -n "$why" ]; then
    failed=$((failed + 1)); echo "FAIL $n: lgtsim $* <- SIG$sig during the $when"; echo "    $why"
    sed 's/^/    | /' "$W/log" | head -8
    (cd "$O" && find . -name '.big.tmp*' -delete; rm -f big.exr)
  fi
}
BIG="render $S --upscale 3 -o big.exr"
signal_case INT render $BIG
signal_case TERM render $BIG
signal_case INT write $BIG
signal_case TERM write $BIG

echo "campaign: $n cases (shard $SHARD_K of $SHARD_N), $failed failed"
[ $failed -eq 0 ]
