"""lgtsim.batch: a batch manifest (``lgtsim batch``'s format, app/batch.h) on Dask distributed.

Each job is ``lgtsim render`` with the manifest's options, run in a worker
process that keeps its scenes loaded across jobs. Resumable as the CLI's batch
(a job whose output and sidecar exist is skipped); a failed job comes back
with its message and the others still run.
"""
from __future__ import annotations

import json
import logging
import os
import sys
from typing import Optional, Union

from . import _lgtsim

_threads_set = None


def _run(name: str, args: list, threads: int) -> dict:
    """One job, in a Dask worker (top level, so the function pickles by name)."""
    global _threads_set
    if _threads_set != threads:
        _lgtsim.set_threads(threads)
        _threads_set = threads
    return _lgtsim._run_batch_job(name, args)


def jobs(manifest: Union[str, os.PathLike, dict], base_dir: Optional[str] = None) -> list:
    """The (name, render flags) of each job of a manifest file or dict (relative paths from ``base_dir``,
    default the manifest file's folder, or the working folder for a dict)."""
    if isinstance(manifest, dict):
        return _lgtsim._parse_manifest(json.dumps(manifest), base_dir or os.getcwd())
    return _lgtsim._read_manifest(os.fspath(manifest))


def batch(manifest: Union[str, os.PathLike, dict], *, scheduler: Optional[str] = None, workers: int = 2,
          threads_per_worker: int = 1, base_dir: Optional[str] = None, progress: bool = True) -> list:
    """Runs every job of ``manifest`` on Dask: a ``LocalCluster`` of ``workers`` processes with
    ``threads_per_worker`` threads each (lgtsim's own threads too), or the cluster at ``scheduler``
    ("tcp://host:8786"). Returns one dict per job: name, output, status ("done", "skipped", "failed"),
    message, ms."""
    from dask.distributed import Client, LocalCluster, as_completed

    todo = jobs(manifest, base_dir)
    if workers < 1 or threads_per_worker < 1:
        raise ValueError(f"workers and threads_per_worker must be >= 1, got {workers}, {threads_per_worker}")
    cluster = None
    if scheduler is None:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=threads_per_worker, processes=True,
                               dashboard_address=None, silence_logs=logging.ERROR)
    client = Client(scheduler or cluster)
    try:
        futures = [client.submit(_run, name, args, threads_per_worker, key=f"lgtsim-{i}-{name}", pure=False)
                   for i, (name, args) in enumerate(todo)]
        results = {}
        for n, future in enumerate(as_completed(futures), 1):
            r = future.result()
            results[future.key] = r
            if progress:
                tail = f": {r['message']}" if r["status"] == "failed" else ""
                print(f"lgtsim: batch: {n}/{len(todo)} {r['name']} {r['status']} ({r['ms']:.0f} ms){tail}",
                      file=sys.stderr)
        return [results[f.key] for f in futures]
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
