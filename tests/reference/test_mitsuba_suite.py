"""Every method against the thin-lens reference suite (suite.py): Mitsuba 3's
thin-lens renders of five scenes (a plane, fine texture, two planes side by
side, a card over a background, a slanted plane) at blurs of 0.5 to 100 px,
pupils of 4 and 6 mm, myopes and hyperopes, cached in
tests/reference/data/suite.npz (make_suite.py regenerates it; Mitsuba is not
needed here). Each case is scored as a bias PSNR (Mitsuba's noise, measured
from two seeds, subtracted) overall, in the depth-edge band and away from it;
the table is printed.

The target (the default against the converged exact trace, linear
reconstruction without plane groups or spread match: no more than 1 dB below
it away from edges and in the edge band, and at least as good as the layered
baseline) is asserted for every (scene, blur). Where the default does not
meet it yet the test is marked xfail (strict=False) with what was measured,
so the run reports the progress (XPASS) as the default improves.

The trace is traced with two seeds at TRACE_SPP and its own noise subtracted
like Mitsuba's. Each estimate scatters by the noise estimates' own scatter
(sqrt(2 / n) of each noise MSE, n the values averaged: 0.8 % on the whole
window), which is 0.1 dB where the bias is 10 dB above the noise floors and
0.4 dB at 15 dB (suite.RESOLVED_DB, where scores are capped); so the
comparisons allow ESTIMATE_DB = 0.5 dB beyond the target. Every input is
fixed (cached renders, fixed seeds, lgtsim's output independent of threads),
so a run reproduces the figures exactly.
"""
import numpy as np
import pytest

import score_suite
import suite

TRACE_SPP = 256
ESTIMATE_DB = 0.5
GROUPS = [(scene, b) for scene in suite.SCENES for b in suite.BLURS_PX]


@pytest.fixture(scope="module")
def rows():
    out = score_suite.run_suite(TRACE_SPP, methods=("default", "layered", "trace"), log=lambda s: None,
                                own_model=False)
    print("\n[ mitsuba suite ] bias PSNR dB against the thin lens, all / edge band / away from edges; "
          f"trace: {TRACE_SPP} spp x 2 seeds, its noise subtracted")
    print(score_suite.table(out, methods=("default", "layered", "trace", "input")))
    return out


def _group(rows, scene, blur):
    return [r for r in rows if r["scene"] == scene and r["blur_px"] == blur]


def _shortfalls(rows, scene, blur, other, margin_db):
    """Cases and bands where the default scores below `other` - margin_db."""
    out = []
    for r in _group(rows, scene, blur):
        s = r["scores"]
        for band in ("edge", "away"):
            d, o = s["default"][band], s[other][band]
            if d is not None and o is not None and d < o - margin_db:
                out.append(f"{suite.case_name(r)} {band}: default {d:.1f} dB, {other} {o:.1f}")
    return out


# Groups where the default is short of the target (the worst case of each
# group quoted as measured on 04919fa; with the full-size box levels and the
# in-focus group the figures moved by up to 0.8 dB and halves 3 px meets the
# target: reports/data/thin_lens_suite.md has the current ones). strict=False,
# so a group that meets the target shows as XPASS.
SHORT_OF_TRACE = {
    ("plane", 10.0): "far focus away: 49.1 against 53.2 dB",
    ("plane", 30.0): "near focus away: 56.1 against 60.6 dB",
    ("fine", 10.0): "far focus away: 53.5 against 55.2 dB",
    ("halves", 1.0): "far focus edge: 31.4 against 33.1 dB",
    ("halves", 3.0): "far focus away: 42.2 against 43.9 dB",
    ("halves", 10.0): "near focus away: 48.6 against 54.9 dB",
    ("halves", 30.0): "far focus away: 57.8 against 63.3 dB",
    # The card's texels are its pixels (48 over 48 px, edges on pixel boundaries): linear interpolation of
    # such an image is the exact box filter of the shifted texture, and the spread match (up to -16 dB
    # here, score_suite.py --departures) takes away what is not there to take.
    ("card", 0.5): "far focus away: 33.9 against 58.6 dB",
    ("card", 1.0): "far focus away: 30.2 against 59.0 dB",
    ("card", 3.0): "far focus away: 40.7 against 59.1 dB",
    ("card", 10.0): "near focus away: 46.8 against 53.9 dB",
    ("card", 30.0): "near focus away: 57.3 against 60.8 dB",
}
# The layered baseline renormalises each blurred layer by its alpha, which in
# front of an in-focus occluder stands in for the hidden background better
# than the plane stack's disocclusion rule: in those edge bands the exact
# trace is as far below it as the default (card 100 px near: 36.0 dB).
SHORT_OF_LAYERED = {
    ("plane", 3.0): "away: 39.7 against 43.1 dB",
    ("plane", 10.0): "away: 49.1 against 54.5 dB",
    ("plane", 30.0): "away: 56.1 against 60.6 dB",
    ("fine", 3.0): "away: 40.1 against 41.1 dB",
    ("fine", 10.0): "away: 53.5 against 55.1 dB",
    ("halves", 3.0): "far focus away: 42.2 against 48.7 dB",
    ("halves", 10.0): "near focus away: 48.6 against 56.2 dB",
    ("halves", 30.0): "near focus edge: 34.8 against 45.3 dB",
    ("halves", 100.0): "near focus edge: 36.1 against 52.8 dB",
    ("card", 3.0): "far focus away: 40.7 against 46.0 dB",
    ("card", 10.0): "near focus away: 46.8 against 55.4 dB",
    ("card", 30.0): "near focus edge: 36.4 against 48.1 dB",
    ("card", 100.0): "near focus edge: 35.4 against 56.1 dB",
}


def _mark(short, reason):
    return [pytest.param(g, marks=pytest.mark.xfail(strict=False, reason=reason + "measured at worst " + short[g]))
            if g in short else g for g in GROUPS]


@pytest.mark.parametrize("group", _mark(SHORT_OF_TRACE, "the default is more than 1 dB below the exact trace: "),
                         ids=[f"{s}-{b:g}px" for s, b in GROUPS])
def test_default_within_1_dB_of_the_exact_trace(rows, group):
    short = _shortfalls(rows, *group, "trace", 1 + ESTIMATE_DB)
    assert not short, "; ".join(short)


@pytest.mark.parametrize("group", _mark(SHORT_OF_LAYERED, "the default is below the layered baseline: "),
                         ids=[f"{s}-{b:g}px" for s, b in GROUPS])
def test_default_at_least_the_layered_baseline(rows, group):
    short = _shortfalls(rows, *group, "layered", ESTIMATE_DB)
    assert not short, "; ".join(short)


# The suite itself: the exact trace models the thin lens (one disc per point,
# the plane model's occlusion), so on the fronto-parallel scenes away from
# depth edges, from 10 px of blur where the interpolation's own spread no
# longer shows, it must agree with Mitsuba to 48 dB (measured 53.1-63.3); a
# wrong depth, focus or scale in a case would cost tens of dB. The slanted
# plane is left out: with the render's 14 planes its ramp is quantised
# (measured 29.7 and 24.9 dB at 10 and 30 px; 38.7 at 30 px with 255 planes).
@pytest.mark.parametrize("group", [g for g in GROUPS if g[1] >= 10 and g[0] != "slant"],
                         ids=lambda g: f"{g[0]}-{g[1]:g}px")
def test_the_references_agree_with_the_exact_trace(rows, group):
    low = [f"{suite.case_name(r)}: {r['scores']['trace']['away']:.1f} dB" for r in _group(rows, *group)
           if r["scores"]["trace"]["away"] is not None and r["scores"]["trace"]["away"] < 48]
    assert not low, "; ".join(low)
