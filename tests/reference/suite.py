"""The thin-lens reference suite: five scenes, each at blurs of 0.5 to 100 px,
rendered by Mitsuba 3 (tests/reference/thin_lens.py's camera and planes) and
cached in tests/reference/data/suite.npz by make_suite.py; what lgtsim is
given (Mitsuba's pinhole image and its depth) and how its image is scored.

Scenes (208 x 208 px input, f = 2000 px; the scored window is the central
96 x 96, the rest is the margin a 100 px blur needs):
  plane    a textured plane (texels about 1.07 px)
  fine     the same plane with texels of 0.4 px: detail the pixels do not hold
  halves   two planes side by side, the left one nearer (a straight depth edge)
  card     a 48 px card over a background (four depth edges and corners)
  slant    a plane slanted about the vertical axis, its diopters a ramp across x

Scale: a thin lens's image does not change when every distance and the
aperture are multiplied by one factor, and an emitting plane's pinhole image
does not change when the plane is scaled about the camera. So one pinhole
image serves a scene at every blur (only its depth values change), and one
thin-lens render serves both pupils (lgtsim gets the depths that give its
pupil the same blur). The blur B of a case is the largest blur diameter in
the scored window; f A dD = B sets the depths (A the pupil, dD the defocus).

Cases: plane and fine at each blur, the eye focused nearer than the plane (a
myope) and farther (a hyperope, sphere -2 D, accommodating to 1 D); halves
with a hyperope (sphere -2 D) accommodating to the near and to the far plane;
card with a myope focused on the near and on the far plane; slant with the
focus at the window's centre (B up to 30 px at its edges; at 100 px the focus
is nearer than the whole ramp and the window's blur runs from 40 to 100 px).

Scores: the bias PSNR of thin_lens.bias_psnr (Mitsuba's noise, measured from
two seeds, subtracted) over the scored pixels that no point outside the input
can reach (a point blurred by b reaches b/2 px), overall, in the edge band
(within B/2 + 2 px of a depth jump) and away from it. At 1024 spp Mitsuba's
noise floor is 44-50 dB; a bias more than RESOLVED_DB (15 dB) below it is not
resolved, and the score is capped there.
"""
import os

import numpy as np

DATA = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data", "suite.npz")
SIZE, WINDOW, FOCAL_PX = 208, 96, 2000.0
OFFSET = (SIZE - WINDOW) // 2  # the window's first row and column in the input
BLURS_PX = (0.5, 1.0, 3.0, 10.0, 30.0, 100.0)
PUPILS_MM = (4.0, 6.0)
REF_PUPIL_MM = 4.0
CODE_SCALE = 4095  # the cache's images are 12-bit codes of 0..1  # Mitsuba's aperture diameter at the world's scale
SCENES = ("plane", "fine", "halves", "card", "slant")
HYPEROPE_D = -2.0
# Card: columns and rows CARD[0] .. CARD[1] - 1 of the input (edges on pixel boundaries).
CARD = (80, 128)
# Slant: the diopters at the input's right edge (u = +U_EDGE) are D_R, at its left edge 2 D_R.
U_EDGE = (SIZE / 2) / FOCAL_PX
SLANT_MAX_RAMP_PX = 30.0


def pixel_u(n=SIZE):
    """The tangent of each column's (or row's) centre: u = (x + 0.5 - SIZE / 2) / f."""
    return (np.arange(n) + 0.5 - SIZE / 2) / FOCAL_PX


def slant_diopters(u, d_right):
    """Diopters of the slanted plane along tangent u: linear in u (a plane), 2 d_right at -U_EDGE, d_right at +U_EDGE."""
    p, q = 1.5 * d_right, -0.5 * d_right / U_EDGE
    return p + q * u


# The window's slant diopters relative to D_R at its centre and its edges.
_SLANT_CENTRE = 1.5
_SLANT_HALF = 0.5 * (WINDOW / 2) / (SIZE / 2)  # diopter change from the window's centre to its edge, / D_R


def case_geometry(scene, blur_px, focus, pupil_mm):
    """Dioptric geometry for lgtsim (and, at REF_PUPIL_MM, for Mitsuba): a dict with 'focus_D' (the eye's focus
    vergence) and the scene's diopters: 'plane_D' (plane, fine), 'near_D', 'far_D' (halves, card) or
    'right_D' (slant, the diopters at the input's right edge). `focus` is 'near' or 'far' ('near' = the eye
    focused nearer than the plane for plane/fine; for slant it is ignored)."""
    fa = FOCAL_PX * pupil_mm * 1e-3  # px of blur per diopter
    dd = blur_px / fa
    if scene in ("plane", "fine"):
        # Focused 1 D: the plane 1 + dD (nearer than focus) or 1 D with the focus at 1 + dD.
        return {"plane_D": 1.0, "focus_D": 1.0 + dd} if focus == "near" else {"plane_D": 1.0 + dd, "focus_D": 1.0}
    if scene in ("halves", "card"):
        g = {"near_D": 1.0 + dd, "far_D": 1.0}
        g["focus_D"] = g["near_D"] if focus == "near" else g["far_D"]
        return g
    ramp = min(blur_px, SLANT_MAX_RAMP_PX)
    d_right = ramp / (fa * _SLANT_HALF)  # the window's edges blur by `ramp` about its centre
    focus_d = _SLANT_CENTRE * d_right
    if blur_px > SLANT_MAX_RAMP_PX:  # nearer than the ramp: the window's far edge blurs by blur_px
        focus_d = (_SLANT_CENTRE - _SLANT_HALF) * d_right + dd
    return {"right_D": d_right, "focus_D": focus_d}


def ref_cases():
    """The Mitsuba renders: (scene, blur, focus); one serves every pupil (and, on one plane, both signs)."""
    out = []
    for scene in SCENES:
        foci = ("near", "far") if scene in ("halves", "card") else ("near",)
        out += [(scene, b, f) for b in BLURS_PX for f in foci]
    return out


def ref_key(scene, blur_px, focus):
    return f"{scene}_{blur_px:g}_{focus}"


def lgt_cases():
    """lgtsim's cases: (scene, blur, focus, pupil, eye kind) and the reference each is scored against."""
    out = []
    for scene, b, f in ref_cases():
        for pupil in PUPILS_MM:
            if scene in ("plane", "fine"):
                out.append(dict(scene=scene, blur_px=b, focus="near", pupil_mm=pupil, eye="myope",
                                ref=ref_key(scene, b, "near")))
                out.append(dict(scene=scene, blur_px=b, focus="far", pupil_mm=pupil, eye="hyperope",
                                ref=ref_key(scene, b, "near")))  # a disc on one plane: the sign does not show
            else:
                out.append(dict(scene=scene, blur_px=b, focus=f, pupil_mm=pupil,
                                eye="hyperope" if scene == "halves" else "myope", ref=ref_key(scene, b, f)))
    return out


def case_name(c):
    return f"{c['scene']} {c['blur_px']:g}px {c['focus']} {c['pupil_mm']:g}mm {c['eye']}"


def eye_options(c):
    """lgtsim.Eye keywords: a myope is relaxed at its far point (sphere = focus vergence, up to 30 D, the
    rest accommodated); the hyperope (sphere -2 D) accommodates to the focus."""
    focus_d = case_geometry(c["scene"], c["blur_px"], c["focus"], c["pupil_mm"])["focus_D"]
    if c["eye"] == "hyperope":
        return {"sphere": HYPEROPE_D, "accommodation": focus_d - HYPEROPE_D, "pupil": c["pupil_mm"]}
    sphere = min(focus_d, 30.0)
    out = {"sphere": sphere, "pupil": c["pupil_mm"]}
    if focus_d > sphere:
        out["accommodation"] = focus_d - sphere
    return out


def depth_m(c, data):
    """The (SIZE, SIZE) depth (z, metres) lgtsim is given for case c."""
    g = case_geometry(c["scene"], c["blur_px"], c["focus"], c["pupil_mm"])
    scene = c["scene"]
    if scene in ("plane", "fine"):
        return np.full((SIZE, SIZE), 1 / g["plane_D"], np.float32)
    if scene in ("halves", "card"):
        return np.where(data[f"{scene}_near"], 1 / g["near_D"], 1 / g["far_D"]).astype(np.float32)
    return np.repeat((1 / slant_diopters(pixel_u(), g["right_D"]))[None, :], SIZE, 0).astype(np.float32)


def blur_map(c, data):
    """Each input pixel's blur diameter (px) for case c."""
    g = case_geometry(c["scene"], c["blur_px"], c["focus"], c["pupil_mm"])
    fa = FOCAL_PX * c["pupil_mm"] * 1e-3
    return fa * np.abs(1 / depth_m(c, data).astype(np.float64) - g["focus_D"])


def _reach_margin_mask(margin):
    inside = np.zeros((WINDOW, WINDOW), bool)
    lo = max(int(np.ceil(margin)) - OFFSET, 0)
    if lo < WINDOW // 2:
        inside[lo:WINDOW - lo, lo:WINDOW - lo] = True
    return inside


def _slant_valid(c):
    """Window pixels that no point of the slanted plane outside the input reaches: |p - q| > b(q) / 2 + 1.5."""
    g = case_geometry(c["scene"], c["blur_px"], c["focus"], c["pupil_mm"])
    fa = FOCAL_PX * c["pupil_mm"] * 1e-3
    xs = np.arange(-2 * SIZE, 3 * SIZE)  # columns of the plane's continuation
    d = slant_diopters((xs + 0.5 - SIZE / 2) / FOCAL_PX, g["right_D"])
    xs, r = xs[d > 0], fa * np.abs(d[d > 0] - g["focus_D"]) / 2 + 1.5
    p = np.arange(OFFSET, OFFSET + WINDOW)
    # Distance from window pixel (py, px) to the nearest point outside the input in column x'.
    out_col = (xs < 0) | (xs >= SIZE)
    dx = np.abs(p[:, None] - xs[None, :]).astype(np.float64)  # (px, x')
    dy_out = np.minimum(p + 1, SIZE - p).astype(np.float64)  # rows: nearest row outside the input
    valid = np.ones((WINDOW, WINDOW), bool)
    for iy, dy in enumerate(dy_out):
        dist = np.where(out_col[None, :], dx, np.hypot(dx, dy))
        valid[iy] = np.all(dist > r[None, :], axis=1)
    return valid


_MASKS = {}


def masks(c, data):
    """(overall, edge band, away) boolean masks over the window for case c."""
    key = (c["scene"], c["blur_px"], c["focus"], c["pupil_mm"], id(data))
    if key not in _MASKS:
        _MASKS[key] = _masks(c, data)
    return _MASKS[key]


def _masks(c, data):
    blur = blur_map(c, data)
    b_max = float(blur[OFFSET:OFFSET + WINDOW, OFFSET:OFFSET + WINDOW].max())
    if c["scene"] == "slant":
        valid = _slant_valid(c)
    else:
        border = np.concatenate([blur[0], blur[-1], blur[:, 0], blur[:, -1]])
        # Hidden surfaces also reach: on halves the far plane lies behind the near one up to the border.
        reach = b_max if c["scene"] == "halves" else float(border.max())
        valid = _reach_margin_mask(reach / 2 + 2)
    # Depth edges: neighbours whose blurs differ by more than a tenth of the window's largest (a ramp's
    # neighbours differ by about B / 96).
    step = max(0.1 * b_max, 0.05)
    jump = np.zeros(blur.shape, bool)
    dx, dy = np.abs(np.diff(blur, axis=1)) > step, np.abs(np.diff(blur, axis=0)) > step
    jump[:, :-1] |= dx
    jump[:, 1:] |= dx
    jump[:-1] |= dy
    jump[1:] |= dy
    band = np.zeros(WINDOW * WINDOW, bool)
    jy, jx = np.nonzero(jump)
    wy, wx = (a.ravel() + OFFSET for a in np.mgrid[0:WINDOW, 0:WINDOW])
    for i in range(0, len(jy), 256):  # the window pixels within b_max / 2 + 2 of a jump (Euclidean)
        d2 = (wy[:, None] - jy[None, i:i + 256]) ** 2 + (wx[:, None] - jx[None, i:i + 256]) ** 2
        band |= np.any(d2 <= (b_max / 2 + 2) ** 2, axis=1)
    band = band.reshape(WINDOW, WINDOW)
    return valid, valid & band, valid & ~band


def load(path=DATA):
    """The cached suite: {key: array}; references as float64 in 0..1."""
    with np.load(path) as z:
        data = {k: z[k] for k in z.files}
    for k in list(data):
        if data[k].dtype == np.uint16:
            data[k] = data[k].astype(np.float64) / CODE_SCALE
    return data


def window(image):
    return np.asarray(image, np.float64)[OFFSET:OFFSET + WINDOW, OFFSET:OFFSET + WINDOW]


# A bias this far below the noise is not resolved: the noise estimate's own scatter (sqrt(2 / n) of it, n the
# values averaged: 0.8 % on the window) is then about a quarter of the bias (1 dB). Scores are capped there.
RESOLVED_DB = 15.0


def bias_psnr(image, m1, m2, mask, own_noise=0.0):
    """thin_lens.bias_psnr without importing Mitsuba: (bias PSNR, noise PSNR) dB over mask, None if the mask
    is empty. `own_noise` (an MSE) is the image's own noise, subtracted too (a stochastic method's mean of two
    seeds: MSE(t1, t2) / 4). The bias PSNR is capped at RESOLVED_DB above the larger noise."""
    if not mask.any():
        return None, None
    mean = (m1 + m2) / 2
    noise = np.mean((m1[mask] - m2[mask]) ** 2) / 4
    bias = max(np.mean((image[mask] - mean[mask]) ** 2) - noise - own_noise, 1e-12)
    cap = 10 * np.log10(1 / max(noise, own_noise)) + RESOLVED_DB
    return min(10 * np.log10(1 / bias), cap), 10 * np.log10(1 / noise)


def score(image_window, c, data, second=None):
    """{'all', 'edge', 'away'}: bias PSNR (dB, None where the mask is empty), with 'noise' (Mitsuba's noise
    PSNR over all scored pixels) and the pixel counts. With `second` (the same method with another seed),
    the mean of the two is scored and their noise subtracted as well."""
    m1, m2 = data[c["ref"] + "_s1"], data[c["ref"] + "_s2"]
    image = image_window if second is None else (image_window + second) / 2
    out, counts = {}, {}
    all_masks = masks(c, data)
    for name, mask in zip(("all", "edge", "away"), all_masks):
        own = 0.0 if second is None or not mask.any() else np.mean((image_window[mask] - second[mask]) ** 2) / 4
        out[name] = bias_psnr(image, m1, m2, mask, own)[0]
        counts[name] = int(mask.sum())
    out["noise"] = bias_psnr(image, m1, m2, all_masks[0])[1]
    out["pixels"] = counts
    return out
