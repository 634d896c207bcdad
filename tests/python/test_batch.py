"""lgtsim.batch on Dask (a LocalCluster of 2 worker processes): every job of a
manifest runs, equals the CLI's render of the same flags bit for bit, a bad
job is reported without losing the others, and a second run skips what is
done."""
import json
import os

import numpy as np
import pytest

import lgtsim
from conftest import cli_image

pytest.importorskip("distributed", reason="lgtsim.batch needs dask.distributed (scripts/install-deps.sh)")


def test_batch_on_dask_runs_reports_and_resumes(exe, scene_dir, tmp_path):
    manifest = {
        "output_dir": str(tmp_path / "out"),
        "defaults": {"crop": "300,200,96,64", "gather": "tree"},
        "scenes": {"moto": {"scene": scene_dir, "depth-scale": 0.4}},
        "eyes": {"m1": {"sphere": 1}, "m2": {"sphere": 2, "pupil": 5}, "astig": {"rx": "-1.00 -1.50 x 20"},
                 "bad": {"sphere": 1, "planes": 0}},
        "output": "{scene}_{eye}.exr",
    }
    results = lgtsim.batch(manifest, workers=2, progress=False)
    status = {r["name"]: r["status"] for r in results}
    assert status == {"moto_m1": "done", "moto_m2": "done", "moto_astig": "done", "moto_bad": "failed"}
    bad = next(r for r in results if r["name"] == "moto_bad")
    assert "--planes" in bad["message"]
    got = lgtsim.read_raw(str(tmp_path / "out" / "moto_m2.exr"))
    want = cli_image(exe, tmp_path, "render", "--scene", scene_dir, "--depth-scale", "0.4", "--sphere", "2",
                     "--pupil", "5", "--crop", "300,200,96,64", "--gather", "tree")
    assert np.array_equal(got, want)
    again = lgtsim.batch(manifest, workers=2, progress=False)
    assert {r["name"]: r["status"] for r in again} == {**status, "moto_m1": "skipped", "moto_m2": "skipped",
                                                       "moto_astig": "skipped"}


def test_bad_manifest_is_refused_before_any_work(tmp_path):
    broken = tmp_path / "broken.json"
    broken.write_text("{")
    with pytest.raises(ValueError, match="broken.json"):
        lgtsim.batch(str(broken), progress=False)
    with pytest.raises(ValueError, match="nobody"):
        lgtsim.batch_jobs({"scenes": {"s": {"scene": "x"}}, "eyes": {"e": {}},
                           "jobs": [{"scene": "s", "eye": "nobody", "output": "o.png"}]})
