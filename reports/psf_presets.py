#!/usr/bin/env python3
"""The PSF gallery of the --zernike presets (reports/figures/psf_presets.png)
and its section of reports/REPORT.md (reports/data/psf_presets.md, which
make_report.py includes): each preset's PSF through lgtsim (the footprint
gather, lgtsim's default), the same with --diffraction, and prysm's
wave-optics PSF of the same wavefront (tests/python/prysm_psf.py), at 555 nm,
6 mm pupil, f = 10000 px (0.34 arcmin per pixel, so the Airy pattern is
resolved: first zero 1.13 px). Each panel's second-moment diameter is taken
in one window per row (blur radius + 5 Airy zero radii) for all three.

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


def lgtsim_psf(lgtsim, tmp, preset, defocus, diffraction, size=0):
    """The PSF as a float array (EXR converted by oiiotool to plain TIFF), the point at 1 D."""
    exr, tif = os.path.join(tmp, "p.exr"), os.path.join(tmp, "p.tif")
    cmd = [lgtsim, "psf", "--zernike", preset, "--pupil", str(PUPIL_MM), "--sphere", f"{1 + defocus}",
           "--diopters", "1", "--focal-px", str(FOCAL_PX), "--normalize", "sum", "-o", exr]
    if diffraction:
        cmd.append("--diffraction")
    if size:
        cmd += ["--size", str(size)]
    print("+", " ".join(cmd), flush=True)
    subprocess.run(cmd, check=True, capture_output=True)
    subprocess.run(["oiiotool", exr, "-d", "float", "--compression", "none", "-o", tif], check=True)
    img = imread(tif).astype(float)
    return (img[..., 0] if img.ndim == 3 else img), " ".join(cmd[1:]).replace(exr, "F.exr")


def diameter(p, window):
    c = p.shape[0] // 2
    yy, xx = np.mgrid[0:p.shape[0], 0:p.shape[1]].astype(float)
    q = np.where((xx - c) ** 2 + (yy - c) ** 2 <= window ** 2, p, 0.0)
    q = q / q.sum()
    mx, my = (q * xx).sum(), (q * yy).sum()
    return 4 * np.sqrt(((q * (xx - mx) ** 2).sum() + (q * (yy - my) ** 2).sum()) / 2)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--lgtsim", default=os.path.join(ROOT, "build", "app", "lgtsim"))
    a = ap.parse_args()
    tmp = tempfile.mkdtemp(prefix="lgtsim_presets_")
    zero = 1.22 * LAMBDA_NM * 1e-9 / (PUPIL_MM * 1e-3) * FOCAL_PX
    fig, axes = plt.subplots(len(ROWS), 3, figsize=(7.5, 2.5 * len(ROWS)))
    table = ["| preset | defocus | window radius | footprint | footprint + diffraction | prysm (wave optics) |",
             "|---|---|---|---|---|---|"]
    cmds = []
    for r, (preset, defocus) in enumerate(ROWS):
        with_d, cmd = lgtsim_psf(a.lgtsim, tmp, preset, defocus, True)
        size = with_d.shape[0]
        plain, _ = lgtsim_psf(a.lgtsim, tmp, preset, defocus, False, size)
        cmds.append(cmd)
        spec = {"output": os.path.join(tmp, "ref.f64"), "size": size, "pupil_mm": PUPIL_MM,
                "wavelength_nm": LAMBDA_NM, "focal_px": FOCAL_PX, "defocus_D": defocus,
                "zernike_um": wearers_view(PRESETS[preset]), "zernike_pupil_mm": PUPIL_MM}
        wave = prysm_psf.prysm_psf(spec, size)
        # The window: the geometric blur's reach (where the plain PSF has energy) + 5 Airy zero radii.
        c = size // 2
        yy, xx = np.mgrid[0:size, 0:size]
        reach = np.sqrt(((xx - c) ** 2 + (yy - c) ** 2)[plain > 1e-6 * plain.max()].max())
        window = reach + 5 * zero
        d = [diameter(p, window) for p in (plain, with_d, wave)]
        table.append(f"| {preset} | {defocus:+.1f} D | {window:.1f} px | {d[0]:.2f} px | {d[1]:.2f} px | "
                     f"{d[2]:.2f} px |")
        half = int(min(c, window + 2))
        for col, (img, title) in enumerate(((plain, "lgtsim (footprint)"), (with_d, "+ --diffraction"),
                                            (wave, "prysm (wave optics)"))):
            ax = axes[r, col]
            crop = img[c - half:c + half + 1, c - half:c + half + 1]
            ax.imshow(np.sqrt(crop / crop.max()), cmap="magma", interpolation="nearest")
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_title(f"{title}\n{preset} {defocus:+.1f} D: {d[col]:.1f} px", fontsize=7)
    fig.text(0.01, -0.01, f"lgtsim {cmds[0]}\n(the other rows alike; column 1 without --diffraction); "
             f"prysm {prysm_psf.prysm.__version__}; square-root intensity", fontsize=6, color="0.35", va="top")
    os.makedirs(os.path.join(ROOT, "reports", "figures"), exist_ok=True)
    fig.savefig(os.path.join(ROOT, "reports", "figures", "psf_presets.png"), dpi=110, bbox_inches="tight")
    md = ["## Point spread functions of the eye presets (`--zernike young`, `--zernike keratoconus`)\n",
          "![preset PSFs](figures/psf_presets.png)\n",
          f"6 mm pupil, 555 nm, f = {FOCAL_PX} px (Airy first zero {zero:.2f} px), the point at 1 D; rows: the "
          "young eye's mean spherical aberration (c(4,0) = +0.13 um) and the keratoconus preset's vertical coma "
          "(c(3,-1) = -2 um), each in focus and with 0.5 D of myopic defocus. Columns: lgtsim's geometric PSF "
          "(footprint gather), the same with `--diffraction`, and prysm's wave-optics PSF of the same wavefront "
          "(`python3 reports/psf_presets.py`). Second-moment diameters, in a circle of the blur's reach plus 5 Airy "
          "zero radii about the point:\n", "\n".join(table) + "\n",
          "Sizes agree within 3 % without diffraction in every row. The young eye's spherical aberration (0.23 "
          "waves RMS) is small: its geometric PSF is a core in a halo, prysm's a diffraction core with faint "
          "rings of about the same second moment, and adding the Airy pattern to the geometric core makes it 10 % "
          "too large in focus (the convolution adds diffraction's variance to a blur that, at under a wave, "
          "already stands for it; at 0.5 D it is 3.5 % large). Keratoconus's coma (3.6 waves RMS) points its "
          "flare down in the wearer's view (an inferior cone: a steeper lower cornea) in lgtsim and in prysm "
          "alike, and diffraction changes its size by 0.1 %. The footprint gather draws the coma's sharp caustic "
          "edges as a smooth teardrop: each pupil cell's beam is a box, not the curved patch a cell of a coma "
          "wavefront maps to (the tree's point rays keep the edges, `HigherOrders.*` has both within 3 % in size).\n"]
    with open(os.path.join(ROOT, "reports", "data", "psf_presets.md"), "w") as f:
        f.write("\n".join(md))
    print("\n".join(table))


if __name__ == "__main__":
    main()
