"""Scores every method against the thin-lens reference suite (suite.py, the
Mitsuba renders cached in tests/reference/data/suite.npz): the default
(footprint gather), the tree (317 rays), the layered-convolution baseline
and the converged exact trace (linear reconstruction, no plane groups, no
spread match: the best any method can do from one RGB-D image), each as a
bias PSNR against the thin lens overall, in the depth-edge band and away
from it; beside them, the default and the tree against their own models'
converged traces (labelled so), and the model departures (docs/model-choices.md).

The traces are stochastic: each is traced with two seeds and scored like
Mitsuba, its own noise (MSE(t1, t2) / 4) subtracted with Mitsuba's, so what
is left is its bias, as if converged.

  PYTHONPATH=build/python python3 tests/reference/score_suite.py [--json OUT] [--departures]
"""
import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import lgtsim  # noqa: E402
import suite  # noqa: E402

PLANE_MERGE_PX = 0.5  # the default render's plane-group tolerance (lgt/footprint_gather.h, kPlaneMergePx)
CROP = f"{suite.OFFSET},{suite.OFFSET},{suite.WINDOW},{suite.WINDOW}"
# Methods scored against the thin lens: name -> (label, how).
RENDERS = {
    "default": ("footprint gather (the default)", {}),
    "tree": ("tree, 317 rays", {"gather": "tree"}),
}
TRACES = {  # name -> (label, trace model options)
    "trace": ("exact trace (linear, no groups, no spread match)", {"reconstruction": "linear"}),
}
# Each method against its own model's converged trace (plain PSNR, the trace's noise subtracted).
OWN_MODEL = {"default": "trace_model", "tree": "trace_nearest"}
MODEL_TRACES = {
    "trace_model": ("the default's model: linear, plane groups 0.5, spread match",
                    {"reconstruction": "linear", "plane_merge": PLANE_MERGE_PX, "match_spread": True}),
    "trace_nearest": ("the tree's model: nearest cell", {"reconstruction": "nearest"}),
}
# Departures (docs/model-choices.md): each scored against the thin lens like the methods.
DEPARTURE_RENDERS = {
    "planes_auto": ("default with --planes auto (blur-size error under 0.25 px)", {"planes": "auto"}),
    "no_groups": ("default with --plane-merge 0 (no plane groups)", {"plane_merge": 0}),
    "lattice8": ("default with --lattice 8 (a finer pupil lattice)", {"lattice": 8}),
}
DEPARTURE_TRACES = {
    "trace_match": ("trace: linear + spread match (no groups)", {"reconstruction": "linear", "match_spread": True}),
    "trace_model": MODEL_TRACES["trace_model"],
}


def lgtsim_scene(c, data):
    color = data[f"{c['scene']}_input"].astype(np.float32)
    return lgtsim.Scene(color, suite.depth_m(c, data), suite.FOCAL_PX)


def _timed(f):
    t0 = time.perf_counter()
    out = f()
    return out, 1e3 * (time.perf_counter() - t0)


def _pair_score(t1, t2, c, data):
    """A stochastic image's score: its mean over two seeds, its noise subtracted as well as Mitsuba's."""
    return suite.score(t1, c, data, second=t2)


def trace_pair(scene, eye, model, spp):
    return [np.asarray(lgtsim.trace(scene, eye, spp=spp, seed=s, crop=CROP, **model), np.float64)
            for s in (1, 2)]


def own_model_psnr(image, pair, mask):
    """PSNR of image against the mean of a trace pair, the pair's noise subtracted (dB)."""
    mean = (pair[0] + pair[1]) / 2
    noise = np.mean((pair[0][mask] - pair[1][mask]) ** 2) / 4
    mse = max(np.mean((image[mask] - mean[mask]) ** 2) - noise, 1e-12)
    return 10 * np.log10(1 / mse)


def run_case(c, data, spp=256, departures=False, methods=("default", "tree", "layered", "trace"), own_model=True):
    """Scores of one case: {method: {'all', 'edge', 'away', 'ms', ...}}; own_model: also the default and the
    tree against their own models' traces."""
    scene = lgtsim_scene(c, data)
    eye = lgtsim.Eye(**suite.eye_options(c))
    out = {"input": suite.score(suite.window(data[f"{c['scene']}_input"]), c, data)}
    images = {}
    renders = {k: v for k, v in RENDERS.items() if k in methods}
    if departures:
        renders.update(DEPARTURE_RENDERS)
    for name, (_, opts) in renders.items():
        image, ms = _timed(lambda: lgtsim.render(scene, eye, **opts))
        images[name] = suite.window(image)
        out[name] = {**suite.score(images[name], c, data), "ms": ms}
    if "layered" in methods:
        image, ms = _timed(lambda: lgtsim.layered(scene, eye))
        out["layered"] = {**suite.score(suite.window(image), c, data), "ms": ms}
    traces = {k: v for k, v in TRACES.items() if k in methods}
    own = {k: MODEL_TRACES[v] for k, v in OWN_MODEL.items() if k in methods and own_model}
    if departures:
        traces.update(DEPARTURE_TRACES)
    pairs = {}
    for name, (_, model) in {**traces, **{OWN_MODEL[k]: v for k, v in own.items()}}.items():
        pair, ms = _timed(lambda: trace_pair(scene, eye, model, spp))
        pairs[name] = pair
        if name in traces:
            out[name] = {**_pair_score(*pair, c, data), "ms": ms / 2, "spp": spp}
    for method, trace_name in OWN_MODEL.items():
        if method in images and trace_name in pairs:
            valid = suite.masks(c, data)[0]
            out[method]["own_model_psnr"] = own_model_psnr(images[method], pairs[trace_name], valid)
    return out


def run_suite(spp=256, departures=False, cases=None, log=print, methods=("default", "tree", "layered", "trace"),
              own_model=True):
    rows = []
    for c in cases or suite.lgt_cases():
        t0 = time.time()
        scores = run_case(c, DATA_CACHE(), spp, departures, methods, own_model)
        rows.append({**{k: v for k, v in c.items()}, "scores": scores})
        log(f"{suite.case_name(c)}: " + ", ".join(
            f"{m} {fmt(s['all'])}/{fmt(s['edge'])}/{fmt(s['away'])}" for m, s in scores.items())
            + f" ({time.time() - t0:.1f} s)")
    return rows


_DATA = {}


def DATA_CACHE():
    if "d" not in _DATA:
        _DATA["d"] = suite.load()
    return _DATA["d"]


def fmt(v):
    return "-" if v is None else f"{v:.1f}"


def table(rows, methods=("default", "tree", "layered", "trace", "input")):
    """Markdown: one line per case, each method's bias PSNR all / edge band / away (dB)."""
    head = "| case | noise dB | " + " | ".join(methods) + " | default vs its model | tree vs its model |"
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in rows:
        s = r["scores"]
        cells = [f"{fmt(s[m]['all'])} / {fmt(s[m]['edge'])} / {fmt(s[m]['away'])}" if m in s else "" for m in methods]
        own = [fmt(s.get(m, {}).get("own_model_psnr")) for m in ("default", "tree")]
        lines.append(f"| {suite.case_name(r)} | {fmt(s['input']['noise'])} | " + " | ".join(cells) + " | "
                     + " | ".join(own) + " |")
    return "\n".join(lines)


# Departures: (label, method with it, the same without it): with - without is what the departure costs (dB).
DEPARTURES = [
    ("14 planes (render --planes 14 against auto)", "default", "planes_auto"),
    ("plane groups (render --plane-merge 0.5 against 0)", "default", "no_groups"),
    ("pupil lattice (auto, n = 3-4, against --lattice 8)", "default", "lattice8"),
    ("spread match (trace linear --match-spread against plain linear)", "trace_match", "trace"),
    ("plane groups in the model (trace --plane-merge 0.5 --match-spread against --match-spread)", "trace_model",
     "trace_match"),
    ("boxes and lattice: the gather against its model's converged trace", "default", "trace_model"),
    ("all: the default against the exact trace", "default", "trace"),
]


def departure_table(rows):
    """Markdown: each departure's cost (dB, negative = worse against the thin lens) at each blur: the median
    over the cases away from edges, then in the edge band, and the worst case overall."""
    blurs = sorted({r["blur_px"] for r in rows})
    head = "| departure | " + " | ".join(f"{b:g} px" for b in blurs) + " |"
    out = [head, "|" + "---|" * (len(blurs) + 1)]
    for label, with_, without in DEPARTURES:
        cells = []
        for b in blurs:
            parts = []
            for band in ("away", "edge", "all"):
                d = [r["scores"][with_][band] - r["scores"][without][band] for r in rows if r["blur_px"] == b
                     and with_ in r["scores"] and without in r["scores"] and r["scores"][with_][band] is not None
                     and r["scores"][without][band] is not None]
                parts.append(None if not d else (float(np.median(d)) if band != "all" else min(d)))
            cells.append(" / ".join(fmt(v) for v in parts))
        out.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", help="write every score here")
    parser.add_argument("--spp", type=int, default=256, help="samples per pixel of each trace seed [256]")
    parser.add_argument("--departures", action="store_true", help="also the model departures (model-choices.md)")
    parser.add_argument("--markdown", help="write the tables here")
    parser.add_argument("--scenes", default=",".join(suite.SCENES))
    args = parser.parse_args()
    scenes = args.scenes.split(",")
    rows = run_suite(args.spp, args.departures, [c for c in suite.lgt_cases() if c["scene"] in scenes])
    text = "Bias PSNR (dB) against Mitsuba's thin lens: all / edge band / away from edges\n\n" + table(rows)
    if args.departures:
        text += "\n\nWhat each departure costs (dB; median away / median in the edge band / worst overall)\n\n"
        text += departure_table(rows)
    print(text)
    if args.markdown:
        with open(args.markdown, "w") as f:
            f.write(text + "\n")
    if args.json:
        meta = {"size": suite.SIZE, "window": suite.WINDOW, "focal_px": suite.FOCAL_PX,
                "reference_spp": int(DATA_CACHE()["meta"][0]), "trace_spp": args.spp,
                "labels": {k: v[0] for k, v in {**RENDERS, **TRACES, **MODEL_TRACES, **DEPARTURE_RENDERS,
                                                **DEPARTURE_TRACES}.items()}}
        with open(args.json, "w") as f:
            json.dump({**meta, "rows": rows, **({"departures": departure_table(rows)} if args.departures else {})},
                      f, indent=1)


if __name__ == "__main__":
    main()
