#!/usr/bin/env python3
"""Builds reports/REPORT.md: every number in it comes from an lgtsim command
run here (the commands are listed beside each chart), on this machine.

Usage: python3 reports/make_report.py [--lgtsim build/app/lgtsim] [--scene data/motorcycle] [--quick]
"""
import argparse
import csv
import datetime
import json
import math
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import time

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import thin_lens_suite  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
REPORTS = os.path.join(ROOT, "reports")
FIG = os.path.join(REPORTS, "figures")
DATA = os.path.join(REPORTS, "data")


def run(cmd, log=None):
    """Runs an lgtsim command line, echoing it; returns (stdout, stderr)."""
    print("+", " ".join(cmd), flush=True)
    t0 = time.time()
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        sys.stderr.write(p.stdout + p.stderr)
        sys.exit(f"report: command failed: {' '.join(cmd)}")
    print(f"  ({time.time() - t0:.1f} s)", flush=True)
    return p.stdout, p.stderr


def rel(path):
    return os.path.relpath(path, ROOT)


def machine():
    cpu = platform.processor() or "unknown CPU"
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    commit = subprocess.run(["git", "-C", ROOT, "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True).stdout.strip()
    return f"{cpu}, {os.cpu_count()} cores, {platform.system()} {platform.release()}; lgtsim commit {commit}"


def read_csv(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def num(v):
    return math.inf if v == "inf" else float(v)


def savefig(fig, name, caption_cmd):
    path = os.path.join(FIG, name)
    fig.text(0.01, -0.01, f"{MACHINE}\n{caption_cmd}", fontsize=6, color="0.35", va="top")
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return rel(path).replace("reports/", "")


def main():
    global MACHINE
    ap = argparse.ArgumentParser()
    ap.add_argument("--lgtsim", default=os.path.join(ROOT, "build", "app", "lgtsim"))
    ap.add_argument("--scene", default=os.path.join(ROOT, "data", "motorcycle"))
    ap.add_argument("--quick", action="store_true", help="smaller sample counts (a smoke run, not the report)")
    ap.add_argument("--reuse", action="store_true", help="reuse bench/table2/study data already in reports/data")
    ap.add_argument("--reuse-suite", action="store_true", help="reuse reports/data/thin_lens_suite.json (the "
                    "thin-lens suite's scores, about 10 minutes on 2 busy cores)")
    ap.add_argument("--reuse-sweep", action="store_true", help="reuse reports/data/blur_sweep.json (the blur sweep "
                    "takes about 6 minutes on 2 quiet cores, an hour on busy ones)")
    a = ap.parse_args()
    L = a.lgtsim
    scene = a.scene
    MACHINE = machine()
    os.makedirs(FIG, exist_ok=True)
    os.makedirs(DATA, exist_ok=True)
    global SCRATCH
    SCRATCH = tempfile.mkdtemp(prefix="lgtsim_report_")  # images a step needs but the report does not keep
    started = time.time()
    md = []
    ref_spp = "256" if a.quick else "1024"

    md.append("# lgtsim report\n")
    md.append(f"Generated {datetime.datetime.utcnow():%Y-%m-%d %H:%M} UTC by `bash reports/run.sh` "
              f"on {MACHINE}. Every figure below is measured by the command printed under it. Timings are "
              f"wall-clock on this machine with TBB's default threads; the load average when the run began was "
              f"{os.getloadavg()[0]:.2f} (other work on the machine slows them)."
              + (" With `--reuse`: the measurements in reports/data are an earlier run's, redrawn here."
                 if a.reuse else "") + "\n")

    # ---- Speed against accuracy (lgtsim bench), both sizes.
    bench_json = os.path.join(DATA, "bench.json")
    bench_cmd = [L, "bench", "--scene", scene, "--sphere", "3", "--pupil", "4", "--sizes", "1,2",
                 "--reference-spp", ref_spp, "--max-spp", "16" if a.quick else "64", "--json", bench_json]
    if not (a.reuse and os.path.exists(bench_json)):
        out, _ = run(bench_cmd)
        with open(os.path.join(DATA, "bench.txt"), "w") as f:
            f.write(out)
    bench = json.load(open(bench_json))["sizes"]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for ax, r in zip(axes, bench):
        rt = r["raytrace"]
        ax.plot([t["ms"] for t in rt], [t["ssim"] for t in rt], "o-", label="Embree ray tracer (stratified)")
        for t in rt:
            ax.annotate(f'{t["spp"]} spp', (t["ms"], t["ssim"]), fontsize=7, xytext=(3, -9),
                        textcoords="offset points")
        ax.plot([r["lgt"]["gather_ms"]], [r["lgt"]["ssim"]], "r*", ms=14,
                label=f'light-gathering tree ({r["lgt"]["rays"]} rays)')
        ax.plot([r["layered"]["ms"]], [r["layered"]["ssim"]], "gs", ms=9, label="layered convolution")
        fpt = r["footprint"]
        ax.plot([fpt["build_ms"] + fpt["gather_ms"]], [fpt["ssim"]], "mD", ms=9,
                label=f'footprint gather, the default ({fpt["cells"]} cells; vs the trace of its model)')
        ax.set_xscale("log")
        ax.set_xlabel("ms per frame (2 threads)")
        ax.set_ylabel(f'SSIM vs {r["reference"]["spp"]}-spp stratified reference')
        ax.set_title(f'{r["width"]}x{r["height"]}, {r["lgt"]["planes"]} planes, S = 3 D, 4 mm pupil')
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8, loc="lower right")
    f_speed = savefig(fig, "speed_accuracy.png", " ".join(["lgtsim"] + bench_cmd[1:]).replace(ROOT + "/", ""))
    md.append("## Speed against accuracy, against the trace of the same plane stack\n")
    md.append("Each method against the converged trace of the plane stack it renders (its own model; the "
              "independent reference is the thin-lens suite below).\n")
    md.append(f"![speed against accuracy]({f_speed})\n")
    md.append("| size | tree build ms | tree gather ms | tree SSIM | tree PSNR | footprint build + gather ms | "
              "footprint SSIM | footprint PSNR | footprint / 1-spp trace | ray tracer 1 spp ms | "
              "equal-time spp | samples ratio (paper 157x) | layered ms | layered SSIM | peak RSS MB |")
    md.append("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    pf = lambda v: v if isinstance(v, str) else f"{v:.2f}"
    for r in bench:
        fpt = r["footprint"]
        md.append(f'| {r["width"]}x{r["height"]} | {r["lgt"]["build_ms"]:.3f} | {r["lgt"]["gather_ms"]:.1f} | '
                  f'{r["lgt"]["ssim"]:.4f} | {pf(r["lgt"]["psnr"])} | '
                  f'{fpt["build_ms"]:.1f} + {fpt["gather_ms"]:.1f} | {fpt["ssim"]:.4f} | {pf(fpt["psnr"])} | '
                  f'{r["footprint_over_one_spp"]:.2f} | '
                  f'{r["raytrace"][0]["ms"]:.1f} | {r["equal_time_spp"]:.2f} | {r["tree_over_raytrace_ratio"]:.0f}x | '
                  f'{r["layered"]["ms"]:.0f} | {r["layered"]["ssim"]:.4f} | {r["peak_rss_mb"]:.0f} |')
    md.append("\nThe tree is scored against the nearest-cell trace (its model), the footprint gather against the "
              "trace with linear reconstruction and its spread match (`trace --reconstruction linear --match-spread`, "
              "its model without the plane groups and boxes it approximates it by); "
              "docs/model-choices.md says how the two models differ.")
    big = bench[-1]
    bf = big["footprint"]
    frame = bf["build_ms"] + bf["gather_ms"]
    md.append(f'\nAt {big["width"]}x{big["height"]}, S = 3 D, the default\'s frame takes {frame:.0f} ms '
              f'(build {bf["build_ms"]:.0f} + gather {bf["gather_ms"]:.0f}; a new eye on a kept scene, the '
              f'viewer\'s frame, {bf["new_eye_ms"]:.0f} ms): {frame / 40:.1f}x issue 11\'s 40 ms goal and '
              f'{frame / (1000 / 60):.1f}x a 60 Hz frame (16.7 ms), at {big["footprint_over_one_spp"]:.2f} of the '
              'ray tracer\'s 1-spp frame (goal 0.25).')
    small = bench[0]
    rt_match = next((t for t in small["raytrace"] if t["ssim"] >= small["lgt"]["ssim"]), None)
    md.append("")
    md.append(f'At {small["width"]}x{small["height"]} the tree gathers {small["lgt"]["rays"]} samples per pixel in '
              f'{small["lgt"]["gather_ms"]:.1f} ms, the time the ray tracer needs for {small["equal_time_spp"]:.2f} '
              f'spp ({small["tree_over_raytrace_ratio"]:.0f}x as many samples in equal time); '
              + (f'the ray tracer needs {rt_match["spp"]} spp ({rt_match["ms"]:.0f} ms) to match the tree\'s SSIM.'
                 if rt_match else f'no ray-tracer setting up to {small["raytrace"][-1]["spp"]} spp reaches the tree\'s '
                 f'SSIM of {small["lgt"]["ssim"]:.4f}.'))
    md.append(f'Layered convolution costs {small["layered"]["ms"]:.0f} ms and scores SSIM {small["layered"]["ssim"]:.4f}: '
              'it blurs each plane in isolation, so its error sits at depth edges (see the stability study).\n')

    md.append("Accuracy of the tree at the README's prescriptions (Motorcycle, depth scale 0.4, 14 planes, 317 "
              f"rays, against a {ref_spp}-spp stratified reference on the centred 160x120 window):\n")
    md.append("| eye | tree gather ms | tree SSIM | tree PSNR dB | layered SSIM | layered PSNR dB |")
    md.append("|---|---|---|---|---|---|")
    for name, eye in (("0.5 D myope, relaxed", ["--sphere", "0.5"]),
                      ("0.5 D myope, focus 0.85 m", ["--sphere", "0.5", "--focus", "0.85"]),
                      ("-0.3 D hyperope", ["--sphere", "-0.3"]),
                      ("S 1, C 3, axis 20", ["--sphere", "1", "--cylinder", "3", "--axis", "20"]),
                      ("S 3", ["--sphere", "3"])):
        pj = os.path.join(DATA, "bench_" + re.sub(r"[^0-9a-z]+", "_", name.lower()).strip("_") + ".json")
        if not (a.reuse and os.path.exists(pj)):
            run([L, "bench", "--scene", scene, "--depth-scale", "0.4", *eye, "--max-spp", "1", "--runs", "3",
                 "--reference-spp", ref_spp, "--json", pj])
        r = json.load(open(pj))
        fmt = lambda v: v if isinstance(v, str) else f"{v:.2f}"
        md.append(f'| {name} | {r["lgt"]["gather_ms"]:.1f} | {r["lgt"]["ssim"]:.4f} | {fmt(r["lgt"]["psnr"])} | '
                  f'{r["layered"]["ssim"]:.4f} | {fmt(r["layered"]["psnr"])} |')
    md.append("\nCommand: `lgtsim bench --scene data/motorcycle --depth-scale 0.4 <eye> --max-spp 1 --runs 3 "
              f"--reference-spp {ref_spp} --json F`.\n")

    # ---- Equal-time comparison image (the paper's Fig. 11).
    eq_spp = max(1, int(small["equal_time_spp"]))
    crop = "230,150,280,200"
    tree_png, rt_png = os.path.join(FIG, "equal_time_tree.png"), os.path.join(FIG, f"equal_time_raytrace.png")
    c1 = [L, "render", "--scene", scene, "--sphere", "3", "--crop", crop, "-o", tree_png]
    c2 = [L, "trace", "--scene", scene, "--sphere", "3", "--crop", crop, "--sampling", "stratified", "--spp",
          str(eq_spp), "--seed", "1", "-o", rt_png]
    run(c1)
    run(c2)
    md.append("## Equal time (the paper's Fig. 11)\n")
    md.append(f"Left: the tree (317 rays). Right: the ray tracer with the samples it traces in the tree's time "
              f"({eq_spp} spp, rounded down from {small['equal_time_spp']:.2f}). Motorcycle 741x500, S = 3 D, "
              f"window {crop}.\n")
    md.append(f"![tree](figures/equal_time_tree.png) ![ray tracer](figures/equal_time_raytrace.png)\n")
    md.append(f"`{' '.join(['lgtsim'] + c1[1:]).replace(ROOT + '/', '')}` and "
              f"`{' '.join(['lgtsim'] + c2[1:]).replace(ROOT + '/', '')}`\n")

    # ---- The blur sweep (issue 11): every method from 1 to 100 px of blur, at both sizes.
    sweep_json = os.path.join(DATA, "blur_sweep.json")
    sweep_cmd = [L, "bench", "--scene", scene, "--blur-sweep", "--sizes", "1,2", "--runs", "1",
                 "--json", sweep_json] + (["--reference-spp", "256", "--blurs", "3,30"] if a.quick else [])
    if not ((a.reuse or a.reuse_sweep) and os.path.exists(sweep_json)):
        out, _ = run(sweep_cmd)
        with open(os.path.join(DATA, "blur_sweep.txt"), "w") as f:
            f.write(out)
    sweep = json.load(open(sweep_json))
    methods = [("footprint", "footprint gather (default)", "mD-"), ("tree_317", "tree, 317 rays", "r*-"),
               ("tree_auto", "tree, --rays auto", "k^--"), ("layered", "layered convolution", "gs-")]
    fig, axes = plt.subplots(len(sweep["sizes"]), 2, figsize=(11, 4 * len(sweep["sizes"])), squeeze=False)
    for (axq, axt), size in zip(axes, sweep["sizes"]):
        pts = size["points"]
        blur = [p["blur_px"] for p in pts]
        for key, label, style in methods:
            axq.plot(blur, [num(p[key]["psnr"]) for p in pts], style, label=label)
            axt.plot(blur, [p[key]["ms"] for p in pts], style, label=label)
        axq.plot(blur, [num(p["raytrace"]["equal_time"]["psnr"]) for p in pts], "co-", label="ray tracer, equal time")
        axt.plot(blur, [p["raytrace"]["equal_quality"]["ms"] for p in pts], "co-",
                 label="ray tracer, equal SSIM to the default")
        axt.plot(blur, [p["raytrace"]["one_spp_ms"] for p in pts], "c:", label="ray tracer, 1 spp")
        axq.axhline(40, color="gray", lw=0.8)
        for ax, yl in ((axq, "PSNR dB vs converged trace (window)"), (axt, "ms per frame")):
            ax.set_xscale("log")
            ax.set_xlabel("largest blur diameter in the frame (px)")
            ax.set_ylabel(yl)
            ax.set_title(f'{size["width"]}x{size["height"]}')
            ax.grid(True, which="both", alpha=0.3)
        axt.set_yscale("log")
        axq.legend(fontsize=7)
        axt.legend(fontsize=7)
    f_sweep = savefig(fig, "blur_sweep.png", " ".join(["lgtsim"] + sweep_cmd[1:]).replace(ROOT + "/", ""))
    md.append("## Any blur: the blur sweep, against each method's own model\n")
    md.append("A relaxed myope whose far plane blurs by 1 to 100 px (the sphere set per point), 4 mm pupil, 14 "
              f"planes; each method scored on a {pts[0]['window'][2]}x{pts[0]['window'][3]} window chosen for the "
              f"most depth-edge pixels, against {sweep['reference_spp']}-spp stratified traces: the footprint gather "
              "against the linear-reconstruction trace with its spread match (`--match-spread`, its model without "
              "the groups and boxes), the others against the nearest-cell trace "
              f"(theirs); 'band' is the pixels within {sweep['edge_band_px']} px of a depth jump of two planes or "
              "more. Times are full frames (the tree with --rays auto is timed on the window and scaled by area); "
              "the equal-SSIM ray tracer is the stratified trace with the fewest spp (doubling) that reaches the "
              "default's SSIM on the window.\n")
    md.append(f"![blur sweep]({f_sweep})\n")
    md.append("| size | blur px | footprint ms | footprint SSIM / PSNR (band) | footprint PSNR vs plain linear / "
              "nearest-cell trace | tree 317 ms | tree 317 SSIM / PSNR | "
              "tree auto rays | tree auto SSIM / PSNR | layered SSIM / PSNR | trace equal-time spp, SSIM | "
              "trace equal-SSIM spp, time / default's | default / 1-spp trace |")
    md.append("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    pf = lambda v: v if isinstance(v, str) else f"{v:.1f}"
    for size in sweep["sizes"]:
        for p in size["points"]:
            fp, t3, ta, lc, rt = p["footprint"], p["tree_317"], p["tree_auto"], p["layered"], p["raytrace"]
            md.append(f'| {size["width"]}x{size["height"]} | {p["blur_px"]:.0f} | {fp["ms"]:.0f} | '
                      f'{fp["ssim"]:.4f} / {pf(fp["psnr"])} ({fp["band_ssim"]:.4f} / {pf(fp["band_psnr"])}) | '
                      f'{pf(fp.get("against_linear", {}).get("psnr", "-"))} / '
                      f'{pf(fp.get("against_nearest", {}).get("psnr", "-"))} | '
                      f'{t3["ms"]:.0f} | {t3["ssim"]:.4f} / {pf(t3["psnr"])} | {ta["rays"]} | '
                      f'{ta["ssim"]:.4f} / {pf(ta["psnr"])} | {lc["ssim"]:.4f} / {pf(lc["psnr"])} | '
                      f'{rt["equal_time"]["spp"]}, {rt["equal_time"]["ssim"]:.4f} | '
                      f'{rt["equal_quality"]["spp"]}{"" if rt["equal_quality"]["reached"] else " (not reached)"}, '
                      f'{rt["equal_quality"]["time_over_default"]:.1f}x | {fp["ms"] / rt["one_spp_ms"]:.2f} |')
    md.append(f"\nCommand: `{' '.join(['lgtsim'] + sweep_cmd[1:]).replace(ROOT + '/', '')}`.\n")

    # ---- Against Mitsuba's thin lens (tests/reference/suite.py): the sweep every method is scored by.
    suite_json = os.path.join(DATA, "thin_lens_suite.json")
    suite_cmd = [sys.executable, os.path.join(ROOT, "tests", "reference", "score_suite.py"), "--departures",
                 "--json", suite_json, "--markdown", thin_lens_suite.case_table_path(REPORTS)]
    if not ((a.reuse or a.reuse_suite) and os.path.exists(suite_json)):
        env_path = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(L))), "python")
        os.environ["PYTHONPATH"] = env_path + os.pathsep + os.environ.get("PYTHONPATH", "")
        run(suite_cmd)
    thin_lens_suite.section(md, json.load(open(suite_json)), savefig,
                            "PYTHONPATH=build/python python3 " + " ".join(suite_cmd[1:]).replace(ROOT + "/", ""))

    # ---- Table 2.
    t2dir = os.path.join(DATA, "table2")
    t2cmd = [L, "table2", "--out", t2dir, "--sweeps"]
    if not (a.reuse and os.path.exists(os.path.join(t2dir, "table2.csv"))):
        run(t2cmd)
    rows = read_csv(os.path.join(t2dir, "table2.csv"))
    paper = {1: (0.959, 34.426, 0.959, 34.401), 2: (0.942, 32.434, 0.942, 32.411), 3: (0.952, 36.382, 0.950, 36.312),
             4: (0.986, 42.220, 0.987, 42.370), 5: (0.991, 43.204, 0.991, 43.078)}
    md.append("## Table 2: the tree against modelled lens captures\n")
    md.append("The captures are **modelled** by wave optics (`lgtsim capture`), not photographed: the paper's "
              "photographs are not public. Paper's figures in parentheses.\n")
    md.append("Each row's magnification, gain and dispersion corrections are fitted from the capture itself by "
              "the Ceres calibration (`lgtsim calibrate`); the figures with the paper's nominal corrections "
              "(appendix A) are beside them in `reports/data/table2/table2.md`. CA renders each channel with its "
              "own power and from the reference in its own magnification (the lens's longitudinal and lateral "
              "colour); NCA renders all channels at green's, as the paper does.\n")
    md.append("| row | S | C | axis | SSIM CA | PSNR CA | SSIM NCA | PSNR NCA | fitted v mm (truth 54) | PSNR CA, nominal corrections |")
    md.append("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        p = paper[int(r["row"])]
        md.append(f'| {r["row"]} | {r["S"]} | {r["C"]} | {r["axis"]} | {float(r["ssim_ca"]):.3f} ({p[0]}) | '
                  f'{float(r["psnr_ca"]):.2f} ({p[1]}) | {float(r["ssim_nca"]):.3f} ({p[2]}) | '
                  f'{float(r["psnr_nca"]):.2f} ({p[3]}) | '
                  f'{r.get("v_fit_mm", "")}{(" +- " + r["v_fit_std_mm"]) if r.get("v_fit_std_mm") not in (None, "", "nan") else ""} | '
                  f'{r.get("psnr_ca_nominal", "")} |')
    worse = [r["row"] for r in rows if float(r["ssim_ca"]) < paper[int(r["row"])][0]
             or float(r["psnr_ca"]) < paper[int(r["row"])][1]]
    md.append("")
    md.append(("Every row meets or beats the paper's SSIM and PSNR." if not worse else
               f"Rows {', '.join(worse)} fall short of the paper's figures.") +
              f" Command: `{' '.join(['lgtsim'] + t2cmd[1:]).replace(ROOT + '/', '')}`; details in "
              f"`reports/data/table2/table2.md`.\n")
    sweeps_csv = os.path.join(t2dir, "sweeps.csv")
    if os.path.exists(sweeps_csv):
        sw = read_csv(sweeps_csv)
        kinds = sorted({r["sweep"] for r in sw})
        fig, axes = plt.subplots(1, len(kinds), figsize=(4 * len(kinds), 3.6))
        axes = axes if len(kinds) > 1 else [axes]
        for ax, k in zip(axes, kinds):
            for row in sorted({r["row"] for r in sw if r["sweep"] == k}):
                pts = [(float(r["value"]), num(r["ssim_ca"])) for r in sw if r["sweep"] == k and r["row"] == row]
                ax.plot(*zip(*pts), "o-", label=f"row {row}")
            ax.set_title(k)
            ax.set_ylabel("SSIM (with CA)")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
        f_sw = savefig(fig, "table2_sweeps.png", " ".join(["lgtsim"] + t2cmd[1:]).replace(ROOT + "/", ""))
        md.append(f"Where the agreement breaks (more noise, a wrong vertex distance, a wrong axis):\n\n![sweeps]({f_sw})\n")

    # ---- PSF gallery and plane maps.
    psfs = [("0.5 D myope, point at 1.19 D", ["--sphere", "0.5", "--diopters", "1.19"]),
            ("-0.3 D hyperope, point at 1 D", ["--sphere", "-0.3", "--diopters", "1"]),
            ("S 1, C 3, axis 20, point at 0.5 D", ["--sphere", "1", "--cylinder", "3", "--axis", "20", "--diopters", "0.5"]),
            ("S 3, point at 0.3 D", ["--sphere", "3", "--diopters", "0.3"])]
    fig, axes = plt.subplots(2, len(psfs), figsize=(3.2 * len(psfs), 6.8))
    for col, (title, args) in enumerate(psfs):
        for row, gather in enumerate(("tree", "footprint")):
            ax = axes[row][col]
            png = os.path.join(FIG, f"psf_{gather}_" + re.sub(r"[^0-9a-z]+", "_", title.lower()).strip("_") + ".png")
            run([L, "psf", "--gather", gather, "--focal-px", "995", "--size", "41", "--normalize", "peak", "-o", png]
                + args)
            ax.imshow(plt.imread(png), cmap="gray", interpolation="nearest")
            ax.set_title(f"{title}\n{'tree, 317 rays' if gather == 'tree' else 'footprint gather (default)'}",
                         fontsize=8)
            ax.axis("off")
    f_psf = savefig(fig, "psf_gallery.png",
                    "lgtsim psf --gather tree|footprint --focal-px 995 --size 41 ... (pupil 4 mm)")
    md.append("## Point spread functions of the paper's prescriptions\n")
    md.append(f"![PSFs]({f_psf})\n")
    md.append("Top: the paper's tree; bottom: the footprint gather, lgtsim's default. Diameters follow "
              "f_px A |D - (S + a)| (tests: `PointSpread.*`, `FootprintPsf.*`); the astigmatic one is a line-like "
              "ellipse along axis + 90 = 110 degrees, as in the paper's Fig. 14. The tree's large disc shows the "
              "regular pupil grid's weakness: a lattice row or column whose rays all round into the same cells "
              "leaves a darker (or brighter) cross through the footprint. The footprint gather's cells are boxes "
              "that tile the pupil, so its discs are uniform at any size.\n")
    # The eye presets' gallery (reports/psf_presets.py, with prysm), run before this script by run.sh.
    presets_md = os.path.join(DATA, "psf_presets.md")
    if os.path.exists(presets_md):
        md.append(open(presets_md).read())
    maps = []
    for k in ("1", "0.4"):
        path = os.path.join(FIG, f"planes_depth_scale_{k}.png")
        run([L, "render", "--scene", scene, "--depth-scale", k, "--sphere", "0.5", "--save-planes", path,
             "-o", os.path.join(SCRATCH, "unused.png")])
        maps.append(f"![planes at depth scale {k}](figures/planes_depth_scale_{k}.png)")
    md.append("## Plane-index maps (14 planes; colours as docs/model-choices.md: red nearest to white farthest)\n")
    md.append("Depth scale 1 (left) and 0.4 (right): `lgtsim render --save-planes F`.\n\n" + " ".join(maps) + "\n")

    # ---- Auto planes and rays.
    md.append("## No more planes and rays than the scene needs\n")
    md.append("| depth scale | eye | --planes auto | occupied | --rays auto | largest blur px |")
    md.append("|---|---|---|---|---|---|")
    for k in ("1", "0.4"):
        for eye in (["--sphere", "3"], ["--sphere", "0.5"], ["--sphere", "1", "--cylinder", "3", "--axis", "20"]):
            _, err = run([L, "render", "--scene", scene, "--depth-scale", k, *eye, "--planes", "auto", "--rays", "auto",
                          "-o", os.path.join(SCRATCH, "auto.png")])
            pm = re.search(r"--planes auto: (\d+) planes \((\d+) occupied\)", err)
            rm = re.search(r"--rays auto: (\d+) rays \(grid radius \d+\) for a largest blur of ([\d.]+) px", err)
            md.append(f"| {k} | {' '.join(eye)} | {pm.group(1)} | {pm.group(2)} | {rm.group(1)} | {rm.group(2)} |")
    md.append("\nThe plane count keeps the blur-size error from depth discretisation under 0.25 px; the ray count "
              "keeps neighbouring rays' cells 0.2 px apart at the largest blur, with at least 16 grid steps "
              "(tests/model_budget_test.cpp checks PSNR >= 40 dB and SSIM >= 0.99 against 255 planes and a dense "
              "grid). An eye chart at one distance gets one plane.\n")

    # ---- Stability study.
    sdir = os.path.join(DATA, "study")
    scmd = [L, "study", "--scene", scene, "--depth-scale", "0.4", "--sphere", "3", "--out", sdir,
            "--reference-spp", ref_spp]
    if not (a.reuse and os.path.exists(os.path.join(sdir, "raytrace_noise.csv"))):
        run(scmd)
    scap = " ".join(["lgtsim"] + scmd[1:]).replace(ROOT + "/", "")
    sw = read_csv(os.path.join(sdir, "sweeps.csv"))
    labels = {"planes": "planes (317 rays) vs 255 planes", "rays": "pupil-grid rays (14 planes) vs dense grid",
              "pupil_mm": "pupil mm (317 rays) vs dense grid", "sphere_D": "defocus S, D (317 rays) vs dense grid",
              "depth_scale": "depth scale (14 planes, 317 rays) vs 255 planes + dense grid"}
    md.append("## Stability: where each method fails\n")
    md.append("Motorcycle, depth scale 0.4, S = 3 D, 4 mm pupil, window 210,130,320,240 unless varied. PSNR on 8-bit sRGB.\n")
    for k, label in labels.items():
        pts = [(float(r["value"]), num(r["psnr"]), num(r["ssim"])) for r in sw if r["sweep"] == k]
        fig, ax = plt.subplots(figsize=(6, 3.4))
        ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-")
        ax.axhline(40, color="r", ls=":", lw=1)
        if k in ("planes", "rays"):
            ax.set_xscale("log")
        ax.set_xlabel(label)
        ax.set_ylabel("PSNR dB")
        ax.grid(alpha=0.3)
        f = savefig(fig, f"study_{k}.png", scap)
        worst = min(pts, key=lambda p: p[1])
        best = max(pts, key=lambda p: p[1])
        md.append(f"![{k}]({f})\n")
        if k == "planes":
            first = next((p for p in pts if p[1] >= 40 and p[2] >= 0.99), None)
            md.append(f"Fewer planes cost little on this scene: {int(pts[0][0])} plane gives {pts[0][1]:.1f} dB, and "
                      + (f"{int(first[0])} planes already meet 40 dB / SSIM 0.99" if first else "none meets 40 dB")
                      + "; the curve is not monotonic because a plane boundary moves across surfaces as NP changes.\n")
        elif k == "rays":
            md.append(f"Too few rays alias: {int(pts[0][0])} rays give {pts[0][1]:.1f} dB; 317 rays give "
                      f"{next(p[1] for p in pts if p[0] == 317):.1f} dB; the error is not monotonic in the ray count "
                      "because the square lattice beats against the pixel grid.\n")
        else:
            short = {"pupil_mm": "a pupil of", "sphere_D": "S =", "depth_scale": "depth scale"}[k]
            unit = {"pupil_mm": " mm", "sphere_D": " D", "depth_scale": ""}[k]
            md.append(f"Worst at {short} {worst[0]:g}{unit}: {worst[1]:.1f} dB (SSIM {worst[2]:.4f}); best at "
                      f"{short} {best[0]:g}{unit}: {best[1]:.1f} dB. 317 rays stay above 40 dB across the sweep"
                      if worst[1] >= 40 else
                      f"Worst at {short} {worst[0]:g}{unit}: {worst[1]:.1f} dB (SSIM {worst[2]:.4f}), below the "
                      f"40 dB budget; best at {short} {best[0]:g}{unit}: {best[1]:.1f} dB")
            md[-1] += ".\n"
    reg = read_csv(os.path.join(sdir, "regions.csv"))
    methods = []
    for r in reg:
        if r["method"] not in methods:
            methods.append(r["method"])
    fig, ax = plt.subplots(figsize=(8, 3.6))
    regions = ["edge_band", "away_from_edges", "filled_depth", "valid_depth"]
    w = 0.8 / len(regions)
    for i, region in enumerate(regions):
        vals = [next((num(r["psnr"]) for r in reg if r["method"] == m and r["region"] == region), 0) for m in methods]
        ax.bar([j + i * w for j in range(len(methods))], vals, w, label=region)
    ax.set_xticks([j + 0.4 - w / 2 for j in range(len(methods))])
    ax.set_xticklabels(methods, fontsize=8)
    ax.set_ylabel(f"PSNR dB vs {ref_spp}-spp stratified")
    ax.legend(fontsize=7)
    ax.grid(axis="y", alpha=0.3)
    f = savefig(fig, "study_regions.png", scap)
    md.append(f"![regions]({f})\n")
    get = lambda m, g: next(num(r["psnr"]) for r in reg if r["method"] == m and r["region"] == g)
    md.append(f"Depth edges: the tree scores {get('tree', 'edge_band'):.1f} dB in the band around depth edges and "
              f"{get('tree', 'away_from_edges'):.1f} dB away from them; layered convolution drops to "
              f"{get('layered', 'edge_band'):.1f} dB at edges ({get('layered', 'away_from_edges'):.1f} dB away), "
              "the partial-occlusion failure the tree's disocclusion rule avoids. The filled unknown-depth pixels "
              f"score {get('tree', 'filled_depth'):.1f} dB for the tree against {get('tree', 'valid_depth'):.1f} dB "
              "on valid depth (the reference sees the same filled depth, so this measures rendering there, not the "
              "fill's truth).\n")
    noise = read_csv(os.path.join(sdir, "raytrace_noise.csv"))
    spp = [float(r["spp"]) for r in noise]
    rmse = [float(r["rmse"]) for r in noise]
    fig, ax = plt.subplots(figsize=(6, 3.4))
    ax.loglog(spp, rmse, "o-", label="ray tracer (stratified)")
    ax.loglog(spp, [rmse[0] / math.sqrt(s) for s in spp], "k:", label="1/sqrt(spp)")
    ax.set_xlabel("samples per pixel")
    ax.set_ylabel("RMSE (8-bit) vs reference")
    ax.legend(fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    f = savefig(fig, "study_raytrace_noise.png", scap)
    slope = (math.log(rmse[-2]) - math.log(rmse[0])) / (math.log(spp[-2]) - math.log(spp[0]))
    md.append(f"![noise]({f})\n")
    md.append(f"The ray tracer's error falls as spp^{slope:.2f} (1/sqrt(spp) would be -0.5; stratification helps at "
              "low counts); at the last points the reference's own noise flattens the curve.\n")

    md.append(f"\n_Report generated in {(time.time() - started) / 60:.1f} minutes._\n")
    with open(os.path.join(REPORTS, "REPORT.md"), "w") as f:
        f.write("\n".join(md))
    print("report: wrote reports/REPORT.md")


if __name__ == "__main__":
    main()
