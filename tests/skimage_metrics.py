#!/usr/bin/env python3
"""scikit-image's SSIM and PSNR of two 8-bit images, the reference that
validate/metrics.cpp is tested against (validate_test.cpp runs this).

usage: skimage_metrics.py A B [X,Y,W,H] [-- A B [X,Y,W,H] ...]  ->  one JSON
object per pair, one a line, on stdout (one process: scikit-image imports once):
  {"ssim", "psnr", "ssim_per_channel": [r, g, b], "psnr_per_channel": [...],
   "skimage_version"}; an infinite PSNR is written as the string "inf".
Exits non-zero (import error) when scikit-image is missing: the test must fail
then, never skip (scripts/install-deps.sh installs it).
"""
import json
import math
import sys

import numpy as np
import skimage
from skimage.io import imread
from skimage.metrics import peak_signal_noise_ratio, structural_similarity


def load(path):
    im = imread(path)
    if im.ndim == 2:
        im = np.stack([im] * 3, axis=-1)
    im = im[..., :3]
    if im.dtype != np.uint8:
        sys.exit(f"{path}: expected an 8-bit image, got {im.dtype}")
    return im


def num(v):
    return "inf" if math.isinf(v) else float(v)


def main():
    groups, cur = [], []
    for arg in sys.argv[1:]:
        if arg == "--":
            groups.append(cur)
            cur = []
        else:
            cur.append(arg)
    groups.append(cur)
    for g in groups:
        compare(*g)


def compare(path_a, path_b, roi=None):
    a, b = load(path_a), load(path_b)
    if roi:
        x, y, w, h = (int(v) for v in roi.split(","))
        a, b = a[y:y + h, x:x + w], b[y:y + h, x:x + w]
    args = dict(gaussian_weights=True, sigma=1.5, use_sample_covariance=False, data_range=255)
    ssim = structural_similarity(a, b, channel_axis=-1, **args)
    per = [structural_similarity(a[..., c], b[..., c], **args) for c in range(3)]
    with np.errstate(divide="ignore"):
        psnr = peak_signal_noise_ratio(a, b, data_range=255)
        psnr_c = [peak_signal_noise_ratio(a[..., c], b[..., c], data_range=255) for c in range(3)]
    print(json.dumps({"ssim": float(ssim), "psnr": num(psnr), "ssim_per_channel": [float(v) for v in per],
                      "psnr_per_channel": [num(v) for v in psnr_c], "skimage_version": skimage.__version__}),
          flush=True)


if __name__ == "__main__":
    main()
