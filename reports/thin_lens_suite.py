"""The report's section on the thin-lens reference suite (tests/reference/suite.py):
the sweep table (each method's worst bias PSNR against Mitsuba's thin lens at
each blur and pupil, away from depth edges and in the edge band, with the
default and the tree against their own models beside them, labelled so) and
the speed-against-accuracy chart, both from score_suite.py's JSON."""
import os

import matplotlib.pyplot as plt

METHODS = [("default", "footprint gather (default)", "mD-"), ("tree", "tree, 317 rays", "r*-"),
           ("layered", "layered convolution", "gs-"), ("trace", "exact trace (linear, no groups)", "co-")]


def _worst(rows, method, band):
    vals = [r["scores"][method][band] for r in rows if method in r["scores"] and r["scores"][method][band] is not None]
    return min(vals) if vals else None


def _median(vals):
    vals = sorted(vals)
    return vals[len(vals) // 2] if vals else None


def _f(v):
    return "-" if v is None else f"{v:.1f}"


def sweep_table(data):
    """Markdown rows: per blur and pupil, each method's worst case (over scenes, foci and eyes)."""
    rows = data["rows"]
    head = ("| blur px | pupil mm | " + " | ".join(f"{label} away / edge" for _, label, _ in METHODS)
            + " | default minus trace, worst (away / edge) | default against its own model | "
              "tree against its own model |")
    out = [head, "|" + "---|" * (head.count("|") - 1)]
    blurs = sorted({r["blur_px"] for r in rows})
    pupils = sorted({r["pupil_mm"] for r in rows})
    for b in blurs:
        for p in pupils:
            g = [r for r in rows if r["blur_px"] == b and r["pupil_mm"] == p]
            cells = [f"{_f(_worst(g, m, 'away'))} / {_f(_worst(g, m, 'edge'))}" for m, _, _ in METHODS]
            gap = []
            for band in ("away", "edge"):
                d = [r["scores"]["default"][band] - r["scores"]["trace"][band] for r in g
                     if r["scores"]["default"][band] is not None and r["scores"]["trace"][band] is not None]
                gap.append(min(d) if d else None)
            own = [_worst_own(g, m) for m in ("default", "tree")]
            out.append(f"| {b:g} | {p:g} | " + " | ".join(cells) + f" | {_f(gap[0])} / {_f(gap[1])} | "
                       + " | ".join(_f(v) for v in own) + " |")
    return "\n".join(out)


def _worst_own(rows, method):
    vals = [r["scores"][method].get("own_model_psnr") for r in rows if method in r["scores"]]
    vals = [v for v in vals if v is not None]
    return min(vals) if vals else None


def chart(data, savefig, caption_cmd):
    """Speed against accuracy: each method's median time per frame against its median bias PSNR (away from
    edges, and in the edge band), one point per blur."""
    rows = data["rows"]
    blurs = sorted({r["blur_px"] for r in rows})
    area = (data["size"] / data["window"]) ** 2  # traces run on the window: scaled to the frame
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for ax, band in zip(axes, ("away", "edge")):
        for m, label, style in METHODS:
            xs, ys = [], []
            for b in blurs:
                g = [r for r in rows if r["blur_px"] == b and r["scores"][m][band] is not None]
                if not g:
                    continue
                ms = _median([r["scores"][m]["ms"] for r in g]) * (area if m == "trace" else 1)
                xs.append(ms)
                ys.append(_median([r["scores"][m][band] for r in g]))
                ax.annotate(f"{b:g}", (xs[-1], ys[-1]), fontsize=6, xytext=(2, 2), textcoords="offset points")
            ax.plot(xs, ys, style, label=label + (f" ({data['trace_spp']} spp)" if m == "trace" else ""))
        ax.set_xscale("log")
        ax.set_xlabel(f"ms per {data['size']}x{data['size']} frame (median over the cases at each blur)")
        ax.set_ylabel("bias PSNR dB against Mitsuba's thin lens (median)")
        ax.set_title("away from depth edges" if band == "away" else "in the depth-edge band")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    return savefig(fig, "thin_lens_speed_accuracy.png", caption_cmd)


def section(md, data, savefig, cmd):
    f = chart(data, savefig, cmd)
    md.append("## Against an independent renderer: the thin-lens suite\n")
    md.append(
        f"Mitsuba 3's thin-lens camera ({data['reference_spp']} spp, two seeds; its noise subtracted) renders five "
        f"scenes (a textured plane, the same with texels of 0.4 px, two planes side by side, a card over a "
        f"background, a slanted plane) at blurs of 0.5 to 100 px; lgtsim gets Mitsuba's pinhole image and its "
        f"depth ({data['size']}x{data['size']} px, f = {data['focal_px']:.0f} px) and is scored on the central "
        f"{data['window']}x{data['window']} px, on the pixels no point outside the input reaches, as a bias PSNR "
        "away from depth edges and within B/2 + 2 px of them (tests/reference/suite.py). Each cell is the worst "
        "case over the scenes, foci (near, far) and eyes (myope, hyperope) at that blur and pupil. The exact "
        "trace is linear reconstruction without plane groups or spread match, traced with two seeds and its own "
        "noise subtracted: the best any method can do from one RGB-D image (under a pixel of blur its "
        "interpolation's own spread shows, so it is not a bound there). The last two columns are the default "
        "and the tree against the converged traces of their own models (linear with plane groups and spread "
        "match; nearest cell): what a test of the model itself sees.\n")
    md.append(f"![thin-lens speed against accuracy]({f})\n")
    md.append(sweep_table(data) + "\n")
    md.append(f"Command: `{cmd}`; every case: reports/data/thin_lens_suite.md.\n")
    if "departures" in data:
        md.append(data["departures"] + "\n")


def case_table_path(report_dir):
    return os.path.join(report_dir, "data", "thin_lens_suite.md")


def main():
    """Redraws the section from reports/data/thin_lens_suite.json and puts it into reports/REPORT.md in place of
    the one there (before Table 2), so the suite can be rescored without rerunning every other measurement."""
    import argparse
    import json
    import sys

    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    import make_report

    ap = argparse.ArgumentParser(description=main.__doc__.splitlines()[0])
    ap.add_argument("--json", default=os.path.join(make_report.DATA, "thin_lens_suite.json"))
    a = ap.parse_args()
    make_report.MACHINE = make_report.machine()
    md = []
    cmd = ("PYTHONPATH=build/python python3 tests/reference/score_suite.py --departures --json "
           "reports/data/thin_lens_suite.json --markdown reports/data/thin_lens_suite.md")
    section(md, json.load(open(a.json)), make_report.savefig, cmd)
    path = os.path.join(make_report.REPORTS, "REPORT.md")
    text = open(path).read()
    head = "## Against an independent renderer: the thin-lens suite\n"
    start = text.find(head)
    end = text.find("## Table 2", start if start >= 0 else 0)
    start = end if start < 0 else start
    with open(path, "w") as f:
        f.write(text[:start] + "\n".join(md) + "\n" + text[end:])
    print(f"wrote the thin-lens section of {path}")


if __name__ == "__main__":
    main()
