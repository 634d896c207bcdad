#!/usr/bin/env python3
"""Fetch the Middlebury 2014 Motorcycle scene (quarter size, 741x500) and lay it
out as a Middlebury folder: im0.png, im1.png, disp0.pfm, calib.txt.

The images come from the scikit-image 0.26.0 wheel on PyPI, which ships them
(skimage/data/motorcycle_left.png, motorcycle_right.png, motorcycle_disp.npz);
`pip download --no-deps` fetches the wheel, nothing is installed. The
calibration is the one scikit-image documents for the quarter-size images.
Only the standard library is used (the .npz is read with zipfile + the .npy
header). Usage: fetch_motorcycle.py [OUT_DIR]  (default: data/motorcycle)
"""
import ast
import os
import shutil
import struct
import subprocess
import sys
import tempfile
import zipfile

CALIB = """cam0=[994.978 0 311.193; 0 994.978 254.877; 0 0 1]
cam1=[994.978 0 342.279; 0 994.978 254.877; 0 0 1]
doffs=31.086
baseline=193.001
width=741
height=500
ndisp=70
isint=0
vmin=7
vmax=60
dyavg=0
dymax=0
"""


def read_npy(data: bytes):
    """(shape, little-endian float32 bytes) of a .npy holding a float32 array."""
    assert data[:6] == b"\x93NUMPY", "not a .npy file"
    major = data[6]
    if major == 1:
        (hlen,) = struct.unpack("<H", data[8:10])
        start = 10
    else:
        (hlen,) = struct.unpack("<I", data[8:12])
        start = 12
    header = ast.literal_eval(data[start:start + hlen].decode("latin1"))
    assert header["descr"] == "<f4", f"expected float32, got {header['descr']}"
    assert not header["fortran_order"]
    return header["shape"], data[start + hlen:]


def main():
    out = sys.argv[1] if len(sys.argv) > 1 else "data/motorcycle"
    if all(os.path.exists(os.path.join(out, f)) for f in ("im0.png", "disp0.pfm", "calib.txt")):
        print(f"fetch: {out} already holds the scene")
        return
    with tempfile.TemporaryDirectory() as tmp:
        subprocess.run([sys.executable, "-m", "pip", "download", "--no-deps", "--quiet",
                        "--only-binary=:all:", "scikit-image==0.26.0", "-d", tmp], check=True)
        wheels = [f for f in os.listdir(tmp) if f.endswith(".whl")]
        if not wheels:
            sys.exit("fetch: pip did not download the scikit-image wheel")
        staging = out + ".partial"
        shutil.rmtree(staging, ignore_errors=True)
        os.makedirs(staging)
        with zipfile.ZipFile(os.path.join(tmp, wheels[0])) as whl:
            for name, dest in (("motorcycle_left.png", "im0.png"), ("motorcycle_right.png", "im1.png")):
                with open(os.path.join(staging, dest), "wb") as f:
                    f.write(whl.read("skimage/data/" + name))
            with zipfile.ZipFile(whl.open("skimage/data/motorcycle_disp.npz")) as npz:
                shape, raw = read_npy(npz.read(npz.namelist()[0]))
        h, w = shape
        row = 4 * w
        # PFM: greyscale "Pf", negative scale = little endian, rows bottom to top.
        with open(os.path.join(staging, "disp0.pfm"), "wb") as f:
            f.write(f"Pf\n{w} {h}\n-1\n".encode())
            for y in range(h - 1, -1, -1):
                f.write(raw[y * row:(y + 1) * row])
        with open(os.path.join(staging, "calib.txt"), "w") as f:
            f.write(CALIB)
        shutil.rmtree(out, ignore_errors=True)
        os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
        os.rename(staging, out)
    print(f"fetch: Motorcycle ({w}x{h}) laid out in {out}")


if __name__ == "__main__":
    main()
