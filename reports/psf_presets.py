#!/usr/bin/env python3
"""The PSF gallery of the --zernike presets (reports/figures/psf_presets.png)
and its section of reports/REPORT.md (reports/data/psf_presets.md, which
make_report.py includes): each preset's PSF through lgtsim (the footprint
gather, lgtsim's default), the same with --diffraction, the tree's with
--diffraction, and prysm's wave-optics PSF of the same wavefront
(tests/python/prysm_psf.py), at 555 nm, 6 mm pupil, f = 10000 px (0.34
arcmin per pixel, so the Airy pattern is resolved: first zero 1.13 px).
Each panel's second-moment diameter is taken in one window per row (blur
radius + 5 Airy zero radii, and 10 radii wider) for all four, with its
total variation distance from prysm; then the keratoconus caustic's TV
against the footprint lattice and the tree's ray count.

usage: python3 reports/psf_presets.py [--lgtsim build/app/lgtsim]
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile

import numpy as np
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "tests", "python"))
import prysm_psf  # noqa: E402
from skimage.io import imread  # noqa: E402

FOCAL_PX, PUPIL_MM, LAMBDA_NM = 10000, 6.0, 555.0
# OSA frame over 6 mm, as core/zernike.cpp's ZernikePreset; the wearer's view
# mirrors x: (-1)^m for cos terms, -(-1)^|m| for sin terms (ToWearersView).
PRESETS = {"young": {12: 0.13}, "keratoconus": {7: -2.0}}
ROWS = [("young", 0.0), ("young", 0.5), ("keratoconus", 0.0), ("keratoconus", 0.5)]


def wearers_view(c):
    out = {}
    for j, v in c.items():
        n, m = prysm_psf.ansi_j_to_nm(j)
        parity = -1.0 if abs(m) % 2 else 1.0
        out[str(j)] = v * (parity if m >= 0 else -parity)
    return out


def lgtsim_psf(lgtsim, tmp, preset, defocus, diffraction, size=0, extra=()):
    """The PSF as a float array (EXR converted by oiiotool to plain TIFF), the point at 1 D."""
    exr, tif = os.path.join(tmp, "p.exr"), os.path.join(tmp, "p.tif")
    cmd = [lgtsim, "psf", "--zernike", preset, "--pupil", str(PUPIL_MM), "--sphere", f"{1 + defocus}",
           "--diopters", "1", "--focal-px", str(FOCAL_PX), "--normalize", "sum", *extra, "-o", exr]
    if diffraction:
        cmd.append("--diffraction")
    if size:
        cmd += ["--size", str(size)]
    print("+", " ".join(cmd), flush=True)
    subprocess.run(cmd, check=True, capture_output=True)
    subprocess.run(["oiiotool", exr, "-d", "float", "--compression", "none", "-o", tif], check=True)
    img = imread(tif).astype(float)
    img = img[..., 0] if img.ndim == 3 else img
    return img / img.sum(), " ".join(cmd[1:]).replace(exr, "F.exr")


def diameter(p, window):
    c = p.shape[0] // 2
    yy, xx = np.mgrid[0:p.shape[0], 0:p.shape[1]].astype(float)
    q = np.where((xx - c) ** 2 + (yy - c) ** 2 <= window ** 2, p, 0.0)
    q = q / q.sum()
    mx, my = (q * xx).sum(), (q * yy).sum()
    return 4 * np.sqrt(((q * (xx - mx) ** 2).sum() + (q * (yy - my) ** 2).sum()) / 2)


def tv(a, b, binning=1):
    """Total variation distance of two PSFs of one size, after summing binning x binning blocks."""
    n = (a.shape[0] // binning) * binning
    blocks = [x[:n, :n].reshape(n // binning, binning, n // binning, binning).sum(axis=(1, 3)) for x in (a, b)]
    return 0.5 * np.abs(blocks[0] / blocks[0].sum() - blocks[1] / blocks[1].sum()).sum()


TREE_RAYS = 200000
COLUMNS = (("lgtsim (footprint)", False, ()), ("footprint + --diffraction", True, ()),
           ("tree + --diffraction", True, ("--gather", "tree", "--rays", str(TREE_RAYS))))


def gallery_row(a, tmp, preset, defocus, zero):
    """The row's three lgtsim PSFs and prysm's, one size, and the row's window."""
    first, cmd = lgtsim_psf(a.lgtsim, tmp, preset, defocus, True)
    size = first.shape[0]
    psfs = [lgtsim_psf(a.lgtsim, tmp, preset, defocus, d, size, extra)[0] for _, d, extra in COLUMNS]
    spec = {"output": os.path.join(tmp, "ref.f64"), "size": size, "pupil_mm": PUPIL_MM,
            "wavelength_nm": LAMBDA_NM, "focal_px": FOCAL_PX, "defocus_D": defocus,
            "zernike_um": wearers_view(PRESETS[preset]), "zernike_pupil_mm": PUPIL_MM}
    psfs.append(prysm_psf.prysm_psf(spec, size))
    # The window: the geometric blur's reach (where the plain PSF has energy) + 5 Airy zero radii.
    c = size // 2
    yy, xx = np.mgrid[0:size, 0:size]
    plain = psfs[0]
    reach = np.sqrt(((xx - c) ** 2 + (yy - c) ** 2)[plain > 1e-6 * plain.max()].max())
    return psfs, reach, cmd


def keratoconus_smoothing(a, tmp, zero):
    """How far the footprint gather's smooth teardrop is from prysm's caustic, against the lattice and the
    tree: total variation in focus with --diffraction, per pixel and in 4 x 4 px blocks (3.5 Airy zero
    radii: the fringes averaged out, the caustic's shape kept)."""
    ref_size = lgtsim_psf(a.lgtsim, tmp, "keratoconus", 0.0, True)[0].shape[0]
    spec = {"output": os.path.join(tmp, "ref.f64"), "size": ref_size, "pupil_mm": PUPIL_MM,
            "wavelength_nm": LAMBDA_NM, "focal_px": FOCAL_PX, "defocus_D": 0.0,
            "zernike_um": wearers_view(PRESETS["keratoconus"]), "zernike_pupil_mm": PUPIL_MM}
    wave = prysm_psf.prysm_psf(spec, ref_size)
    rows = ["| keratoconus in focus, with --diffraction | TV vs prysm | TV, 4 x 4 px blocks | peak / prysm's |",
            "|---|---|---|---|"]
    variants = [(f"footprint, lattice {n}" + (" (auto)" if n == 16 else ""), ("--lattice", str(n)))
                for n in (16, 32, 64)]
    variants += [(f"tree, {r} rays", ("--gather", "tree", "--rays", str(r))) for r in (20000, TREE_RAYS)]
    for name, extra in variants:
        p = lgtsim_psf(a.lgtsim, tmp, "keratoconus", 0.0, True, ref_size, extra)[0]
        rows.append(f"| {name} | {tv(p, wave):.3f} | {tv(p, wave, 4):.3f} | {p.max() / wave.max():.2f} |")
    return rows


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--lgtsim", default=os.path.join(ROOT, "build", "app", "lgtsim"))
    a = ap.parse_args()
    tmp = tempfile.mkdtemp(prefix="lgtsim_presets_")
    zero = 1.22 * LAMBDA_NM * 1e-9 / (PUPIL_MM * 1e-3) * FOCAL_PX
    fig, axes = plt.subplots(len(ROWS), 4, figsize=(10, 2.5 * len(ROWS)))
    table = ["| preset | defocus | window radius | footprint | footprint + diffraction | tree + diffraction | "
             "prysm (wave optics) | in reach + 15 zero radii: footprint + diffr. / tree + diffr. / prysm |",
             "|---|---|---|---|---|---|---|---|"]
    cmds = []
    for r, (preset, defocus) in enumerate(ROWS):
        psfs, reach, cmd = gallery_row(a, tmp, preset, defocus, zero)
        cmds.append(cmd)
        window = reach + 5 * zero
        d = [diameter(p, window) for p in psfs]
        wide = [diameter(p, reach + 15 * zero) for p in psfs[1:]]
        t = [tv(p, psfs[3]) for p in psfs[:3]]
        table.append(f"| {preset} | {defocus:+.1f} D | {window:.1f} px | {d[0]:.2f} px (TV {t[0]:.2f}) | "
                     f"{d[1]:.2f} px (TV {t[1]:.2f}) | {d[2]:.2f} px (TV {t[2]:.2f}) | {d[3]:.2f} px | "
                     f"{wide[0]:.2f} / {wide[1]:.2f} / {wide[2]:.2f} px |")
        c = psfs[0].shape[0] // 2
        half = int(min(c, window + 2))
        titles = [col[0] for col in COLUMNS] + ["prysm (wave optics)"]
        for col, (img, title) in enumerate(zip(psfs, titles)):
            ax = axes[r, col]
            crop = img[c - half:c + half + 1, c - half:c + half + 1]
            ax.imshow(np.sqrt(crop / crop.max()), cmap="magma", interpolation="nearest")
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_title(f"{title}\n{preset} {defocus:+.1f} D: {d[col]:.1f} px", fontsize=7)
    fig.text(0.01, -0.01, f"lgtsim {cmds[0]}\n(the other rows alike; column 1 without --diffraction, column 3 "
             f"with --gather tree --rays {TREE_RAYS}); prysm {prysm_psf.prysm.__version__}; square-root intensity",
             fontsize=6, color="0.35", va="top")
    os.makedirs(os.path.join(ROOT, "reports", "figures"), exist_ok=True)
    fig.savefig(os.path.join(ROOT, "reports", "figures", "psf_presets.png"), dpi=110, bbox_inches="tight")
    smoothing = keratoconus_smoothing(a, tmp, zero)
    md = ["## Point spread functions of the eye presets (`--zernike young`, `--zernike keratoconus`)\n",
          "![preset PSFs](figures/psf_presets.png)\n",
          f"6 mm pupil, 555 nm, f = {FOCAL_PX} px (Airy first zero {zero:.2f} px), the point at 1 D; rows: the "
          "young eye's mean spherical aberration (c(4,0) = +0.13 um) and the keratoconus preset's vertical coma "
          "(c(3,-1) = -2 um), each in focus and with 0.5 D of myopic defocus. Columns: lgtsim's geometric PSF "
          "(footprint gather), the same with `--diffraction`, the tree's with `--diffraction` "
          f"({TREE_RAYS} rays), and prysm's wave-optics PSF of the same wavefront "
          "(`python3 reports/psf_presets.py`). Second-moment diameters in a circle of the blur's reach plus 5 "
          "Airy zero radii about the point, each with its total variation (TV) distance from prysm's PSF, and in "
          "the last column the same diameters in a circle 10 zero radii wider:\n", "\n".join(table) + "\n",
          "**Young eye in focus.** Its spherical aberration (0.23 waves RMS) is small, and with the Airy pattern "
          "the geometric PSF is about 10 % larger than prysm's in the narrow window (footprint +10 %, tree +9 %), "
          "under 3 % in the wide one. The "
          "rule is not what is wrong: for a pupil function A exp(i k W), the PSF's second moment is the Airy "
          "pattern's (the pupil edge's, the same whatever W) plus the variance of grad W over the pupil (the "
          "geometric PSF's), exactly, at any size of aberration, which is what convolving the geometric PSF with "
          "the Airy pattern gives. What the convolution gets wrong at small aberration is where that variance "
          "lies: prysm's PSF keeps a sharp diffraction core and carries the same variance far out in its rings, "
          "so any finite window finds it narrower, less so the wider the window "
          "(`Diffraction.YoungEyeInFocusExcessLiesInTheWindowNotTheVariance`: the excess variance shrinks with "
          "the window: the tree + Airy +10.5, +6.1, +2.6 % at 5, 10, 15 zero radii). Its shape (a core of the "
          "right width and a faint halo) is beyond a geometric image convolved with one kernel; with 0.5 D of defocus the blur dominates and the sizes "
          "agree within 4 %.\n",
          "**Keratoconus.** Its coma (3.6 waves RMS) points its flare down in the wearer's view (an inferior "
          "cone: a steeper lower cornea) in lgtsim and in prysm alike, and diffraction changes its size by 0.1 %. "
          "The footprint gather draws the coma's sharp caustic edges as a smooth teardrop: each pupil cell's beam "
          "is a box, not the curved patch a cell of a coma wavefront maps to. The tree's point rays keep the "
          "edges; both are within 3 % of prysm in size (`HigherOrders.GeometricMomentsMatchPrysmAtLargeAberration`). "
          "How far each is from the wave-optics PSF in shape, in focus with `--diffraction` (TV 0 = equal, 1 = "
          "disjoint; per pixel the TV also counts prysm's interference fringes, which no geometric PSF has, and "
          "in 4 x 4 px blocks those are averaged out):\n", "\n".join(smoothing) + "\n",
          "The automatic lattice (16 cells in radius for an eye with higher orders) spreads the caustic's bright "
          "tip over its cells: in blocks it is 0.30 from prysm and its peak about an eighth of prysm's. A finer "
          "lattice brings the caustic in (32: 0.19, 64: 0.10 in blocks) towards the tree's 0.08, whose peak is "
          "higher than prysm's (a ray caustic is singular; diffraction bounds the wave's). `render --lattice 64` "
          "and `psf --lattice 64` give it at (64/16)^2 = 16 times the cells of the automatic choice, which stays "
          "16 for speed (docs/model-choices.md, \"Higher orders in the rays\"); so `render --zernike "
          "keratoconus` shows by default the smoothed teardrop of column 2, not the caustic of columns 3 and 4.\n"]
    with open(os.path.join(ROOT, "reports", "data", "psf_presets.md"), "w") as f:
        f.write("\n".join(md))
    print("\n".join(table))
    print("\n".join(smoothing))


if __name__ == "__main__":
    main()
