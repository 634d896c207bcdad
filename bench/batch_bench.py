#!/usr/bin/env python3
"""Jobs per second of lgtsim.batch on Dask: LocalClusters of 1 and 2 worker
processes with one thread each, on the same jobs (one scene x N eyes, tree
gather, EXR outputs), measured in one run, with the ratio 2 workers / 1 (the
issue's target: at least 1.6x on 2 cores). Cluster start-up is left out (the
workers are started and warmed with one job first), so the figure is the
steady rate a dataset sees. Prints the load average it ran under.

    python3 bench/batch_bench.py --scene data/motorcycle --jobs 20
"""
import argparse
import logging
import os
import tempfile
import time

import lgtsim
from lgtsim.batch import _run
from dask.distributed import Client, LocalCluster, wait


def manifest(scene, n, out, gather, crop):
    m = {"output_dir": out, "scenes": {"moto": {"scene": scene, "depth-scale": 0.4}},
         "eyes": {f"s{k}": {"sphere": round(0.1 * k, 3)} for k in range(n)}, "output": "{scene}_{eye}.exr",
         "defaults": {"gather": gather}}
    if crop:
        m["defaults"]["crop"] = crop
    return m


def rate(workers, jobs):
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                      silence_logs=logging.ERROR) as cluster, Client(cluster) as client:
        warm = [client.submit(_run, "warm", jobs[0][1], 1, pure=False, workers=[w])
                for w in client.scheduler_info()["workers"]]
        wait(warm)
        t = time.perf_counter()
        futures = [client.submit(_run, name, args, 1, pure=False) for name, args in jobs]
        results = client.gather(futures)
        seconds = time.perf_counter() - t
    failed = [r for r in results if r["status"] == "failed"]
    assert not failed, failed[0]["message"]
    return len(jobs) / seconds, seconds


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scene", required=True)
    ap.add_argument("--jobs", type=int, default=20)
    ap.add_argument("--gather", default="tree")
    ap.add_argument("--crop", default="")
    a = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f} (1 min), {os.cpu_count()} cores")
    figures = {}
    for workers in (1, 2):
        with tempfile.TemporaryDirectory() as out:
            jobs = lgtsim.batch_jobs(manifest(os.path.abspath(a.scene), a.jobs, out, a.gather, a.crop))
            figures[workers] = rate(workers, jobs)
            print(f"dask {workers} worker(s) x 1 thread: {figures[workers][0]:.2f} jobs/s "
                  f"({a.jobs} jobs in {figures[workers][1]:.2f} s)")
    print(f"ratio 2 workers / 1: {figures[2][0] / figures[1][0]:.2f}x")


if __name__ == "__main__":
    main()
