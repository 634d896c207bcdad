"""The typed Python API: Eye and RenderOptions made from the table the CLI's
flags and the viewer's keys come from (view/parameters.h; the C++ side:
viewer_test OneTable.*), and Scene from the arrays numpy users hold, against
the CLI bit for bit (np.array_equal: the same library calls on the same
values)."""
import io
import subprocess

import numpy as np
import pytest
from PIL import Image

import lgtsim
from conftest import cli_image, run_cli


def render_help_flags(exe):
    _, out, _ = run_cli(exe, "render", "--help")
    return {w.split("=")[0].split(":")[0] for w in out.split() if w.startswith("--")}


def test_keywords_are_the_tables_fields(exe):
    eye = {f["keyword"] for f in lgtsim.fields("eye")}
    model = {f["keyword"] for f in lgtsim.fields("model")} | {f["keyword"] for f in lgtsim.fields("budget")}
    props = lambda cls: {k for k, v in vars(cls).items() if isinstance(v, property)}
    assert props(lgtsim.Eye) == eye and "vertex_mm" in eye and "zernike" in eye
    assert props(lgtsim.RenderOptions) == model and "gather" in model
    flags = render_help_flags(exe)
    for f in lgtsim.fields("eye") + lgtsim.fields("model") + lgtsim.fields("budget"):
        assert f["flag"] in flags, f["flag"]
        assert f["keyword"] == f["name"].replace("-", "_")


def test_values_are_checked_as_the_cli_checks_them(exe, scene_dir):
    with pytest.raises(ValueError, match=r"--vertex-mm: 50 is outside 0\.\.30 mm"):
        lgtsim.Eye(wearing="-1", vertex_mm=50)
    status, _, err = run_cli(exe, "render", "--scene", scene_dir, "--wearing", "-1", "--vertex-mm", "50", "-o", "x.png")
    assert status == 2 and "--vertex-mm: 50 is outside 0..30 mm" in err
    with pytest.raises(ValueError, match="unknown option 'sphre'.*sphere"):
        lgtsim.Eye(sphre=1)
    with pytest.raises(ValueError, match="--gather: 'magic' is not one of"):
        lgtsim.RenderOptions(gather="magic")
    with pytest.raises(ValueError, match="expected a number or text, got a bool"):
        lgtsim.Eye(sphere=True)


def test_eye_is_a_typed_value():
    e = lgtsim.Eye(sphere=0.5, pupil=6, zernike="young")
    assert e.sphere == 0.5 and e.pupil == "6" and e.cylinder is None and e.vertex_mm == 12
    assert e.flags() == ["--sphere", "0.5", "--zernike", "young", "--pupil", "6"]
    assert e.replace(sphere=None).sphere is None and e.replace(sphere=1) != e
    assert e == lgtsim.Eye(pupil="6", sphere=0.5, zernike="young")


def test_stats_are_typed(scene):
    r = lgtsim.Renderer(scene)
    r.render(lgtsim.Eye(sphere=1, focus=0.5, amplitude=0.5))
    s = r.stats
    assert isinstance(s["eye"]["pupil_mm"], float) and s["eye"]["target_reached"] is False
    assert s["eye"]["warnings"] and "cannot focus" in s["eye"]["warnings"][0]
    c = lgtsim.compare(scene.color, scene.color)
    assert c["ssim"] == pytest.approx(1.0)


@pytest.fixture(scope="module")
def small_files(tmp_path_factory):
    """A 96x64 colour PNG and an inverse-depth map (.npy) with two anchors' values."""
    d = tmp_path_factory.mktemp("arrays")
    rng = np.random.default_rng(3)
    srgb = rng.integers(0, 256, (64, 96, 3), dtype=np.uint8)
    Image.fromarray(srgb).save(d / "c.png")
    xx = np.linspace(0.3, 2.0, 96, dtype=np.float32)
    inverse = np.tile(xx, (64, 1)) + np.float32(0.1) * (np.arange(64, dtype=np.float32)[:, None] > 32)
    np.save(d / "inv.npy", inverse.astype(np.float32))
    return d, srgb, inverse.astype(np.float32)


ANCHORS = [(5, 10, 2.5), (90, 50, 0.6)]
ANCHOR_FLAGS = ["--depth-kind", "inverse", "--depth-anchor", "5,10,2.5", "--depth-anchor", "90,50,0.6"]


def test_inverse_depth_array_with_anchors_equals_cli(exe, tmp_path, small_files):
    d, srgb, inverse = small_files
    want = cli_image(exe, tmp_path, "render", "--color", d / "c.png", "--depth", d / "inv.npy", *ANCHOR_FLAGS,
                     "--focal-px", 300, "--sphere", 2, "--pupil", 5)
    from_png = np.asarray(Image.open(d / "c.png").convert("RGB"))  # uint8 sRGB, as imread gives it
    scene = lgtsim.Scene(from_png, inverse, focal_px=300, depth_kind="inverse", depth_anchor=ANCHORS)
    got = lgtsim.Renderer(scene).render(lgtsim.Eye(sphere=2, pupil=5))
    assert np.array_equal(got, want)
    # The same scene from the files: the uint8 array decodes as the PNG does, to the bit.
    loaded = lgtsim.load_scene(color=str(d / "c.png"), depth=str(d / "inv.npy"), focal_px=300,
                               depth_kind="inverse", depth_anchor=["5,10,2.5", "90,50,0.6"])
    assert np.array_equal(scene.color, loaded.color) and np.array_equal(scene.depth, loaded.depth)


def test_float_srgb_array_renders_as_the_png(exe, tmp_path, small_files):
    """Floats in 0-1 as torchvision gives them, with color_space="srgb": the PNG's image. Tolerance: the same
    8-bit image; the floats may differ by an ulp (numpy's v / 255 against OpenImageIO's integer conversion)."""
    d, srgb, inverse = small_files
    want = cli_image(exe, tmp_path, "render", "--color", d / "c.png", "--depth", d / "inv.npy", *ANCHOR_FLAGS,
                     "--focal-px", 300, "--sphere", 2)
    scene = lgtsim.Scene(srgb / 255.0, inverse, focal_px=300, color_space="srgb", depth_kind="inverse",
                         depth_anchor=ANCHORS)
    got = lgtsim.Renderer(scene).render(lgtsim.Eye(sphere=2))
    enc = lambda img: np.asarray(Image.open(io.BytesIO(_png_bytes(img))))
    assert np.array_equal(enc(got), enc(want))
    # Without color_space the floats are linear: a brighter, different image.
    linear = lgtsim.Scene(srgb / 255.0, inverse, focal_px=300, depth_kind="inverse", depth_anchor=ANCHORS)
    assert linear.color.mean() > scene.color.mean() * 1.5


def _png_bytes(linear):
    """8-bit sRGB PNG bytes of a linear image, through lgtsim's own encoder."""
    import tempfile, os
    with tempfile.TemporaryDirectory() as t:
        p = os.path.join(t, "x.png")
        lgtsim.write_image(p, linear, sidecar=False)
        return open(p, "rb").read()


def test_integer_arrays_are_srgb_and_written_as_given(tmp_path, small_files):
    d, srgb, inverse = small_files
    with pytest.raises(ValueError, match="sRGB-encoded"):
        lgtsim.Scene(srgb, inverse, focal_px=300, color_space="linear", depth_kind="inverse",
                     depth_anchor=ANCHORS)
    lgtsim.write_image(tmp_path / "u8.png", srgb, sidecar=False)
    assert np.array_equal(np.asarray(Image.open(tmp_path / "u8.png")), srgb)
    with pytest.raises(ValueError, match="integers have no unit"):
        lgtsim.Scene(srgb, np.full((64, 96), 1500, np.uint16), focal_px=300)


def test_millimetres_given_as_metres_warn(small_files):
    d, srgb, inverse = small_files
    depth_mm = np.full((64, 96), 1500.0, np.float32)
    with pytest.warns(UserWarning, match="median depth is 1500 m.*read as metres.*mm"):
        lgtsim.Scene(srgb, depth_mm, focal_px=300)
    with pytest.warns(UserWarning, match="depth scale of 1000"):
        lgtsim.Scene(srgb, depth_mm / 1000, focal_px=300, depth_scale=1000)
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        lgtsim.Scene(srgb, depth_mm, focal_px=300, depth_units="mm")  # stated: no warning
