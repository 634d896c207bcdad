"""The Python package against the CLI: the same inputs give the same floats,
bit for bit (np.array_equal, no tolerance: both make the same library calls
in the same order, and the EXR files the CLI writes hold float32 exactly)."""
import json

import numpy as np
import pytest

import lgtsim
from conftest import cli_image, run_cli

MOTORCYCLE = ("--depth-scale", "0.4")


@pytest.mark.parametrize("eye,extra", [
    (dict(sphere=0.5, pupil=4), ()),                                   # the default footprint gather
    (dict(rx="-0.50 -1.00 x 20", focus=0.9), ("--gather", "tree")),   # the paper's tree, clinical Rx
    (dict(sphere=3, pupil=6), ("--border", "mirror", "--planes", "auto")),
    (dict(sphere=0.25, pupil=3, zernike="young"), ("--diffraction",)),   # a preset HOA eye, diffraction
    (dict(sphere=1), ("--lca",)),
    (dict(sphere=3), ("--plane-merge", "0")),                         # the plane_merge keyword
])
def test_render_equals_cli(exe, scene_dir, scene, tmp_path, eye, extra):
    e = lgtsim.Eye(**eye)
    want = cli_image(exe, tmp_path, "render", "--scene", scene_dir, *MOTORCYCLE, *e.flags(), *extra)
    flags = {"--lca", "--diffraction"}
    switches = {f.lstrip("-"): True for f in extra if f in flags}
    rest = [f for f in extra if f not in flags]
    options = {rest[i].lstrip("-").replace("-", "_"): rest[i + 1] for i in range(0, len(rest), 2)}
    got = lgtsim.Renderer(scene, **options).render(e, **switches)
    assert got.dtype == np.float32 and got.shape == (scene.height, scene.width, 3)
    assert np.array_equal(got, want)


def test_scene_from_arrays_equals_loaded_scene(scene):
    """Renderer(color, depth, focal_px=...) from numpy gives the loaded scene's image."""
    e = lgtsim.Eye(sphere=1.0)
    a = lgtsim.Renderer(scene).render(e)
    b = lgtsim.Renderer(scene.color, scene.depth, focal_px=scene.focal_px).render(e)
    assert np.array_equal(a, b)


def test_trace_grid_equals_cli(exe, scene_dir, scene, tmp_path):
    e = lgtsim.Eye(sphere=1.0)
    crop = "300,200,64,48"
    want = cli_image(exe, tmp_path, "trace", "--scene", scene_dir, *MOTORCYCLE, *e.flags(), "--sampling", "grid",
                     "--crop", crop)
    got = lgtsim.trace(scene, e, sampling="grid", crop=crop)
    assert np.array_equal(got, want)


@pytest.mark.parametrize("model", [dict(plane_merge=2), dict(match_spread=True),  # 2: 0.5 alone moves this crop < 1e-4
                                   dict(plane_merge=0.5, match_spread=True),  # render's model
                                   dict(plane_merge=0.5, match_spread=True, lattice=16)])  # render --lattice 16's
def test_trace_footprint_model_equals_cli(exe, scene_dir, scene, tmp_path, model):
    """trace's --plane-merge and --match-spread as keywords: the CLI's image, and not the plain linear trace's
    (so the keyword reached the tracer)."""
    e = lgtsim.Eye(sphere=1.0)
    crop = "300,200,48,32"
    flags = [f for k, v in model.items() for f in (["--" + k.replace("_", "-")] + ([] if v is True else [str(v)]))]
    want = cli_image(exe, tmp_path, "trace", "--scene", scene_dir, *MOTORCYCLE, *e.flags(), "--spp", "16",
                     "--reconstruction", "linear", *flags, "--crop", crop)
    got = lgtsim.trace(scene, e, spp=16, reconstruction="linear", crop=crop, **model)
    assert np.array_equal(got, want)
    plain = lgtsim.trace(scene, e, spp=16, reconstruction="linear", crop=crop)
    assert np.abs(got - plain).max() > 1e-4
    if "lattice" in model:  # the lattice reached the tracer: another lattice's groups and match
        auto = lgtsim.trace(scene, e, spp=16, reconstruction="linear", crop=crop,
                            **{k: v for k, v in model.items() if k != "lattice"})
        assert np.abs(got - auto).max() > 1e-4


def test_trace_refuses_as_the_cli(scene):
    e = lgtsim.Eye(sphere=1.0)
    crop = "300,200,8,8"
    with pytest.raises(ValueError, match="--match-spread applies to --reconstruction linear"):
        lgtsim.trace(scene, e, match_spread=True, crop=crop)
    with pytest.raises(ValueError, match="--plane-merge applies to --reconstruction linear"):
        lgtsim.trace(scene, e, plane_merge=0.5, crop=crop)
    with pytest.raises(ValueError, match="--plane-merge"):
        lgtsim.trace(scene, e, reconstruction="linear", plane_merge=9, crop=crop)
    with pytest.raises(ValueError, match="--reconstruction"):
        lgtsim.trace(scene, e, reconstruction="cubic", crop=crop)
    with pytest.raises(ValueError, match="--lattice applies"):  # only to the gather's model, as the CLI says
        lgtsim.trace(scene, e, lattice=3, crop=crop)
    with pytest.raises(ValueError, match="--lattice must be 1 to 64"):
        lgtsim.trace(scene, e, reconstruction="linear", match_spread=True, lattice=65, crop=crop)


@pytest.mark.parametrize("gather", ["footprint", "tree"])
def test_psf_equals_cli(exe, tmp_path, gather):
    e = lgtsim.Eye(sphere=3, pupil=4)
    out = tmp_path / "psf.exr"
    from conftest import run_cli
    status, _, err = run_cli(exe, "psf", "--diopters", 0.5, *e.flags(), "--focal-px", 995, "--gather", gather,
                             "--normalize", "sum", "-o", out)
    assert status == 0, err
    want = lgtsim.read_raw(str(out))
    got = lgtsim.psf(e, 0.5, 995, gather=gather)
    assert np.array_equal(got, want[..., 0] if want.ndim == 3 else want)


@pytest.fixture(scope="module")
def lens_capture(exe, tmp_path_factory):
    """A chart photographed without and through a +1 D trial lens, as tests/bad_input/campaign.sh makes
    them: `lgtsim chart` (chart.png, chart.json) and `lgtsim capture` (cap.jpg, cap_reference.jpg)."""
    d = tmp_path_factory.mktemp("calibrate")
    for args in (("chart", "-o", d / "chart.png", "--width", 480, "--height", 320),
                 ("capture", "--chart", d / "chart.png", "--sphere", 1, "-o", d / "cap.jpg")):
        status, _, err = run_cli(exe, *args)
        assert status == 0, err
    return d


def test_calibrate_equals_cli(exe, lens_capture):
    """lgtsim.calibrate gives the dict `lgtsim calibrate --json` writes: every key, every value equal
    (both parse the same flags and call the same fit; JSON holds the doubles exactly)."""
    d = lens_capture
    files = dict(reference=d / "cap_reference.jpg", capture=d / "cap.jpg", layout=d / "chart.json")
    status, _, err = run_cli(exe, "calibrate", "--reference", files["reference"], "--capture", files["capture"],
                             "--layout", files["layout"], "--lens", "1 0 0", "--json", d / "fit.json")
    assert status == 0, err
    with open(d / "fit.json") as f:
        want = json.load(f)
    # A spherical lens cannot tell its magnification from the camera's scale: the fit says so, as the CLI does.
    with pytest.warns(UserWarning, match="camera's scale"):
        got = lgtsim.calibrate(files["reference"], files["capture"], lens="1 0 0", layout=files["layout"])
    assert got == want
    assert isinstance(got["vertex_distance_mm"], float) and got["fiducials_matched"] > 0  # a fit, not an empty dict


def test_calibrate_refuses_as_the_cli(lens_capture):
    d = lens_capture
    with pytest.raises(ValueError, match="trial lens 'abc'"):
        lgtsim.calibrate(d / "cap_reference.jpg", d / "cap.jpg", lens="abc")
    with pytest.raises(ValueError, match="--vertex-guess"):
        lgtsim.calibrate(d / "cap_reference.jpg", d / "cap.jpg", lens="1 0 0", vertex_guess=0)
    with pytest.raises(ValueError, match="no such file"):
        lgtsim.calibrate(d / "none.jpg", d / "cap.jpg", lens="1 0 0")
    with pytest.raises(ValueError, match="--bogus"):  # a keyword that is no calibrate flag
        lgtsim.calibrate(d / "cap_reference.jpg", d / "cap.jpg", lens="1 0 0", bogus=3)
