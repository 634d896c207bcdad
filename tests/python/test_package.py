"""The package's own behaviour: refusals, the persistent renderer, threads,
the GIL, arrays in and out."""
import json
import os
import threading
import time

import numpy as np
import pytest

import lgtsim


def test_bad_eye_is_refused_with_the_cli_message():
    with pytest.raises(ValueError, match=r"--sphere: 40(\.0)? is outside -30\.\.30 D"):
        lgtsim.Eye(sphere=40)
    with pytest.raises(ValueError, match="--pupil"):
        lgtsim.Eye(pupil=50)
    with pytest.raises(ValueError, match="not both"):
        lgtsim.Eye(rx="-1.00", sphere=1)


def test_bad_scene_arrays_are_refused(scene):
    c, d = scene.color, scene.depth
    with pytest.raises(ValueError, match="differ in size"):
        lgtsim.Scene(c, d[:-1], scene.focal_px)
    with pytest.raises(ValueError, match="shape"):
        lgtsim.Scene(np.ascontiguousarray(c[..., :2]), d, scene.focal_px)
    bad = d.copy()
    bad[0, 0] = np.nan
    lgtsim.Scene(c, bad, scene.focal_px)  # unknown depth is filled, as the loaders do
    with pytest.raises(ValueError):
        lgtsim.Renderer(c, d)  # no focal length
    with pytest.raises(ValueError, match="--planes"):
        lgtsim.Renderer(scene, planes=0)


def test_missing_file_is_named(tmp_path):
    with pytest.raises(ValueError, match="nope.png"):
        lgtsim.read_image(str(tmp_path / "nope.png"))
    with pytest.raises(ValueError, match="nope"):
        lgtsim.load_scene(str(tmp_path / "nope"))


def test_same_image_whatever_the_thread_count(scene):
    e = lgtsim.Eye(sphere=2, pupil=5)
    r = lgtsim.Renderer(scene)
    lgtsim.set_threads(1)
    try:
        one = r.render(e)
    finally:
        lgtsim.set_threads(0)
    assert np.array_equal(one, r.render(e))


def test_render_releases_the_gil(scene):
    """Another Python thread runs while a render is in C++: with the GIL held it could not count."""
    r = lgtsim.Renderer(scene)
    e = lgtsim.Eye(sphere=3, pupil=6)
    counts, done = [0], threading.Event()

    def count():
        while not done.is_set():
            counts[0] += 1
    t = threading.Thread(target=count)
    t.start()
    try:
        before = counts[0]
        r.render(e)
        during = counts[0] - before
    finally:
        done.set()
        t.join()
    assert during > 1000, f"the counting thread advanced only {during} times during the render"


def test_stats_and_write_read_round_trip(scene, tmp_path):
    r = lgtsim.Renderer(scene, gather="tree")
    img = r.render(lgtsim.Eye(sphere=0.5))
    s = r.stats
    assert s["gather"] == "tree" and s["planes"] == 14 and s["rays"] == 317
    assert s["gather_ms"] > 0 and len(s["plane_diopters"]) == 14
    path = tmp_path / "x.exr"
    lgtsim.write_image(str(path), img)
    assert np.array_equal(lgtsim.read_raw(str(path)), img)
    # A sidecar, as the CLI writes one; metadata goes into it.
    side = json.loads((tmp_path / "x.exr.json").read_text())
    assert side["lgtsim_version"] == lgtsim.__version__ and side["output"] == "x.exr"
    lgtsim.write_image(tmp_path / "y.png", img, metadata={"sphere": 0.5})
    assert json.loads((tmp_path / "y.png.json").read_text())["metadata"] == {"sphere": 0.5}
    lgtsim.write_image(tmp_path / "z.png", img, sidecar=False)
    assert not (tmp_path / "z.png.json").exists()
    with pytest.raises(ValueError):
        lgtsim.write_image(str(tmp_path / "x.bogus"), img)


def test_compare(scene):
    a = lgtsim.render(scene, lgtsim.Eye(sphere=0.5))
    same = lgtsim.compare(a, a)
    # SSIM's mean of 1s in double rounds to within a few ulps of 1; PSNR of equal images is "inf".
    assert same["ssim"] == pytest.approx(1.0, abs=1e-12) and same["mse"] == 0 and same["psnr"] == "inf"
    other = lgtsim.compare(a, scene.color)
    assert 0 < other["ssim"] < 0.999 and 10 < other["psnr"] < 60


def test_renderer_builds_rays_only_when_the_eye_changes(scene):
    r = lgtsim.Renderer(scene)
    a, b = lgtsim.Eye(sphere=1), lgtsim.Eye(sphere=2)
    first = r.render(a)
    assert r.stats["ray_builds"] == 1
    again = r.render(a)
    assert r.stats["ray_builds"] == 1 and r.stats["build_ms"] == 0
    assert np.array_equal(first, again)
    r.render(b)
    assert r.stats["ray_builds"] == 2
    assert np.array_equal(r.render(a), lgtsim.render(scene, a))  # the held state changes nothing


def test_depth_sources_through_load_scene(scene_dir, scene, tmp_path):
    """The CLI's depth sources reach Python as keywords: Motorcycle's own disparity gives the folder's scene
    exactly (the same formula); relative inverse depth through two known pixels gives it to 1e-5 relative
    (float32 inverse values carry 1/Z to ~1e-7; 1e-5 leaves room for the two-point fit)."""
    color = f"{scene_dir}/im0.png"
    disparity = lgtsim.load_scene(color=color, depth=f"{scene_dir}/disp0.pfm", depth_kind="disparity",
                                  calib=f"{scene_dir}/calib.txt", depth_scale=0.4)
    assert np.array_equal(disparity.depth, scene.depth)
    z = scene.depth
    lgtsim.write_image(str(tmp_path / "inv.exr"), (3.0 / z + 0.2).astype(np.float32))
    anchors = [f"{x},{y},{float(z[y, x])!r}" for x, y in ((100, 250), (600, 400))]
    inverse = lgtsim.load_scene(color=color, depth=str(tmp_path / "inv.exr"), depth_kind="inverse",
                                depth_anchor=anchors, focal_px=scene.focal_px)
    assert np.max(np.abs(inverse.depth / z - 1)) < 1e-5


def test_version_is_the_cli_s(exe):
    from conftest import run_cli
    status, out, _ = run_cli(exe, "--version")
    assert status == 0 and out.strip() == f"lgtsim {lgtsim.__version__}"


def test_write_image_on_a_full_disk_raises_and_leaves_nothing(tmp_path):
    """A child interpreter under `ulimit -f` 8 KiB (SIGXFSZ ignored, so write()
    returns EFBIG as on a full disk) writes each format: each raises, and the
    folder holds no partial file and no temporary afterwards."""
    import subprocess
    import sys
    child = r"""
import resource, signal, sys
import numpy as np
import lgtsim
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
resource.setrlimit(resource.RLIMIT_FSIZE, (8192, 8192))
img = np.random.default_rng(1).random((200, 300, 3), dtype=np.float32)
for ext in ("png", "jpg", "tif", "exr", "pfm", "npy"):
    try:
        lgtsim.write_image(f"{sys.argv[1]}/x.{ext}", img)
        print(f"{ext}: no error")
    except Exception as e:
        print(f"{ext}: {type(e).__name__}: {e}")
"""
    r = subprocess.run([sys.executable, "-c", child, str(tmp_path)], capture_output=True, text=True, timeout=120)
    print(r.stdout)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.split("\n")
    for ext in ("png", "jpg", "tif", "exr", "pfm", "npy"):
        line = next(l for l in lines if l.startswith(ext + ":"))
        assert "cannot write" in line and "File too large" in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_nan_images_and_non_files_are_refused(tmp_path):
    a = np.full((32, 32, 3), np.nan, dtype=np.float32)
    with pytest.raises(ValueError, match="NaN"):
        lgtsim.compare(a, np.zeros_like(a))
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    for path in (str(fifo), "/dev/zero"):  # a FIFO once blocked forever, /dev/zero was read to 4 GiB
        with pytest.raises(ValueError, match="not a regular file"):
            lgtsim.Eye(sphere=1, zernike=path)
