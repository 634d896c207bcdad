#!/usr/bin/env python3
"""Python's persistent renderer against the CLI, measured in one run.

For each eye: the CLI's own `render --stats` figure (build_ms + gather_ms,
inside one process, the median of --repeat runs) against the wall time of
`Renderer.render(eye)` from Python for a fresh eye (the rays are built, as in
the CLI) and for a repeated one (no build), each the median of --repeat
calls. The ratio Python / CLI is the binding's overhead (the target: within
10 %). Prints the load average it ran under.

    python3 bench/python_bench.py --exe build/app/lgtsim --scene data/motorcycle
"""
import argparse
import os
import statistics
import subprocess
import tempfile
import time

import lgtsim


def cli_ms(exe, scene, eye, gather):
    with tempfile.TemporaryDirectory() as d:
        out = subprocess.run([exe, "render", "--scene", scene, "--depth-scale", "0.4", *eye.flags(), "--gather", gather,
                              "--stats", "-o", os.path.join(d, "x.exr")], capture_output=True, text=True, check=True)
    stats = dict(line.split(" ", 1) for line in out.stdout.splitlines() if " " in line)
    return float(stats["build_ms"]) + float(stats["gather_ms"])


def python_ms(renderer, eyes):
    times = []
    for e in eyes:
        t = time.perf_counter()
        renderer.render(e)
        times.append((time.perf_counter() - t) * 1e3)
    return statistics.median(times)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--exe", required=True)
    ap.add_argument("--scene", required=True)
    ap.add_argument("--repeat", type=int, default=5)
    a = ap.parse_args()
    scene = lgtsim.load_scene(a.scene, depth_scale=0.4)
    print(f"load average {os.getloadavg()[0]:.2f} (1 min), {os.cpu_count()} cores")
    print(f"{'gather':10s} {'sphere':>6s} {'CLI build+gather ms':>20s} {'Python fresh eye ms':>20s} "
          f"{'ratio':>6s} {'Python same eye ms':>19s}")
    for gather in ("footprint", "tree"):
        r = lgtsim.Renderer(scene, gather=gather)
        for sphere in (0.5, 3.0):
            eye = lgtsim.Eye(sphere=sphere)
            cli = statistics.median(cli_ms(a.exe, a.scene, eye, gather) for _ in range(a.repeat))
            # Fresh eyes: a new pupil each call (1e-9 mm apart) forces a rebuild of the rays, as the CLI does.
            fresh = python_ms(r, [lgtsim.Eye(sphere=sphere, pupil=4 + 1e-9 * i) for i in range(a.repeat)])
            same = python_ms(r, [eye] * a.repeat)
            print(f"{gather:10s} {sphere:6.1f} {cli:20.1f} {fresh:20.1f} {fresh / cli:6.2f} {same:19.1f}")


if __name__ == "__main__":
    main()
