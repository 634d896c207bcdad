#!/usr/bin/env python3
"""prysm's wave-optics PSF of an eye, the independent reference that the
geometric PSF with higher-order aberrations and the diffraction option are
tested against (tests/hoa_test.cpp runs this, as validate_test.cpp runs
skimage_metrics.py).

usage: prysm_psf.py SPEC.json [SPEC.json ...]  ->  for each spec, the PSF
as raw little-endian float64, size x size, row-major, rows down, summing to
1, written to spec["output"]; one JSON line per spec on stdout:
{"output", "size", "prysm_version"}. A spec:
  {"output", "size" (odd side in pixels, the point at the centre pixel),
   "pupil_mm", "wavelength_nm", "focal_px" (one pixel = 1 / focal_px rad),
   "defocus_D": the eye's power minus the point's dioptric distance (P - D),
   "zernike_um": {"j": c, ...} OSA/ANSI, the wearer's view (display frame),
   "zernike_pupil_mm": the diameter they are stated over,
   "sub": samples per pixel side (odd; default 15)}

The wavefront, OSA sign (W > 0 leads): W = defocus_D |p|^2 / 2 + sum c_j Z_j
(p / R). prysm puts the image of a leading tilt at +grad W with its y up the
rows; lgtsim's image has y down the rows, so prysm's PSF is flipped up-down.
Each pixel integrates sub x sub samples of prysm's matrix-DFT focus; the pupil
has 1024 samples across. Exits non-zero when prysm is missing: the test must
fail then, never skip (scripts/install-deps.sh installs it).
"""
import json
import sys

import numpy as np
import prysm
from prysm.coordinates import cart_to_polar, make_xy_grid
from prysm.geometry import circle
from prysm.polynomials import ansi_j_to_nm, zernike_nm
from prysm.propagation import Wavefront

PUPIL_SAMPLES = 1024
SUB = 15  # samples per pixel side unless the spec says "sub"


def prysm_psf(spec, size):
    d = spec["pupil_mm"]
    x, y = make_xy_grid(PUPIL_SAMPLES, diameter=d)
    r, t = cart_to_polar(x, y)
    amp = circle(d / 2, r)
    r_m = r * 1e-3
    w_m = spec.get("defocus_D", 0.0) * r_m**2 / 2
    rz = spec.get("zernike_pupil_mm", d) / 2
    for j, c in spec.get("zernike_um", {}).items():
        n, m = ansi_j_to_nm(int(j))
        w_m = w_m + c * 1e-6 * zernike_nm(n, m, r / rz, t, norm=True)
    wf = Wavefront.from_amp_and_phase(amp, w_m * 1e9, spec["wavelength_nm"] * 1e-3, x[0, 1] - x[0, 0])
    # One pixel is 1 / focal_px rad: with 1 um pixels the focal length is focal_px um.
    sub = int(spec.get("sub", SUB))
    field = wf.focus_fixed_sampling(spec["focal_px"] * 1e-3, 1.0 / sub, size * sub)
    fine = np.abs(field.data) ** 2
    psf = fine.reshape(size, sub, size, sub).sum(axis=(1, 3))
    psf = np.flipud(psf)
    return psf / psf.sum()


def main():
    for path in sys.argv[1:]:
        with open(path) as f:
            spec = json.load(f)
        size = int(spec["size"])
        if size < 1 or size % 2 == 0:
            sys.exit(f"{path}: size must be odd and positive, got {size}")
        prysm_psf(spec, size).astype("<f8").tofile(spec["output"])
        print(json.dumps({"output": spec["output"], "size": size, "prysm_version": prysm.__version__}), flush=True)


if __name__ == "__main__":
    main()
