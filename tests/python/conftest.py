"""Shared fixtures: the lgtsim executable and the Motorcycle scene that ctest
passes in (LGTSIM_EXE, LGTSIM_SCENE_DIR; tests/CMakeLists.txt), and the
package under test from the build tree (PYTHONPATH) or the installed one."""
import os
import subprocess

import numpy as np
import pytest

import lgtsim


@pytest.fixture(scope="session")
def exe():
    path = os.environ.get("LGTSIM_EXE")
    if not path:
        pytest.fail("LGTSIM_EXE is not set (run through ctest)")
    return path


@pytest.fixture(scope="session")
def scene_dir():
    path = os.environ.get("LGTSIM_SCENE_DIR")
    if not path or not os.path.exists(os.path.join(path, "im0.png")):
        pytest.fail(f"LGTSIM_SCENE_DIR={path!r} holds no Middlebury scene (run through ctest)")
    return path


@pytest.fixture(scope="session")
def scene(scene_dir):
    return lgtsim.load_scene(scene_dir, depth_scale=0.4)


def run_cli(exe, *args):
    """Runs `lgtsim ARGS`, returning (status, stdout, stderr)."""
    p = subprocess.run([exe, *map(str, args)], capture_output=True, text=True, timeout=600)
    return p.returncode, p.stdout, p.stderr


def cli_image(exe, tmp_path, *args, name="out.exr"):
    """The float image `lgtsim ARGS -o out.exr` writes (EXR float: exact)."""
    out = tmp_path / name
    status, _, err = run_cli(exe, *args, "-o", out)
    assert status == 0, err
    return lgtsim.read_raw(str(out))
