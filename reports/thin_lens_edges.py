"""Depth edges against Mitsuba 3's thin lens: where the plane model and its
disocclusion rule meet real occlusion.

A textured foreground plane (x < 0, at 0.3 m) stands before a textured
background (3 m); the edge falls between two pixel columns. lgtsim gets
Mitsuba's pinhole image and the depth of each pixel, which is all an RGB-D
image holds: nothing of the background behind the foreground. Each method
is scored against the thin lens (bias PSNR, Mitsuba's noise from two seeds
subtracted: tests/reference/thin_lens.py) in the band of columns within
half the larger blur + 2 px of the edge, and away from it.

  PYTHONPATH=build/python python3 reports/thin_lens_edges.py [--json OUT]
(about a minute on 2 cores)."""
import argparse
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests", "reference"))
import lgtsim  # noqa: E402
import thin_lens  # noqa: E402

NEAR_M, FAR_M, PUPIL_MM = 0.3, 3.0, 8.0
CAMERA = thin_lens.Camera(96, 20.0)


def shapes():
    tan = np.tan(np.radians(CAMERA.fov_deg / 2))
    far = thin_lens.plane(FAR_M, FAR_M * tan * 1.5, thin_lens.texture(7))
    near_half = NEAR_M * tan * 1.5
    near = thin_lens.plane(NEAR_M, near_half, thin_lens.texture(8, floor=0.3), x_range=(-2 * near_half, 0))
    return {"far": far, "near": near}


def score(images, m1, m2, blur_px):
    size = CAMERA.size
    margin = int(np.ceil(blur_px / 2)) + 2
    columns = np.abs(np.arange(size) + 0.5 - size / 2) < blur_px / 2 + 2
    rows = np.zeros((size, size), bool)
    rows[margin:size - margin, margin:size - margin] = True
    out = {}
    for band, in_band in (("edge", columns), ("away", ~columns)):
        mask = rows & in_band[None, :]
        out[band] = {name: round(thin_lens.bias_psnr(im, m1, m2, mask)[0], 1) for name, im in images.items()}
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", help="write the scores here")
    args = parser.parse_args()
    s = shapes()
    sharp = CAMERA.render(s, 256, 0)
    distance = CAMERA.distance(s)
    depth = np.where(distance < (NEAR_M + FAR_M) / 2, NEAR_M, FAR_M).astype(np.float32)
    scene = lgtsim.Scene(sharp.astype(np.float32), depth, CAMERA.focal_px)
    rows = []
    for label, focus_m in (("focus on the near plane", NEAR_M), ("focus on the far plane", FAR_M),
                           ("focus between (1 m)", 1.0)):
        m1, m2 = (CAMERA.render(s, 256, seed, focus_m, PUPIL_MM) for seed in (1, 2))
        eye = lgtsim.Eye(sphere=1 / focus_m, pupil=PUPIL_MM)
        blurs = [CAMERA.focal_px * PUPIL_MM * 1e-3 * abs(1 / d - 1 / focus_m) for d in (NEAR_M, FAR_M)]
        images = {"footprint": lgtsim.render(scene, eye), "tree": lgtsim.render(scene, eye, gather="tree"),
                  "trace": lgtsim.trace(scene, eye, spp=1024), "input": sharp}
        rows.append({"case": label, "blur_px": {"near": round(blurs[0], 1), "far": round(blurs[1], 1)},
                     **score(images, m1, m2, max(blurs))})
    print("| case | blur near / far px | band | footprint | tree (317) | trace (1024 spp) | input |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        for band in ("edge", "away"):
            p = r[band]
            print(f"| {r['case']} | {r['blur_px']['near']} / {r['blur_px']['far']} | {band} | {p['footprint']} | "
                  f"{p['tree']} | {p['trace']} | {p['input']} |")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"near_m": NEAR_M, "far_m": FAR_M, "pupil_mm": PUPIL_MM, "size": CAMERA.size,
                       "focal_px": CAMERA.focal_px, "rows": rows}, f, indent=1)


if __name__ == "__main__":
    main()
