"""Every output format the CLI writes, read by each reader installed here
(numpy, PIL, tifffile, imageio, OpenCV): each reader that the docs say reads a
format must read it and give the same pixels; each that the docs say cannot
must still fail (else docs/outputs.md is out of date). The MP4 and GIF are
decoded and their size, frame count and frame rate checked.

ctest runs it (output_readers) with LGTSIM_EXE and LGTSIM_SCENE_DIR set."""
import importlib
import json
import os
import subprocess

import numpy as np
import pytest

CROP = "300,200,81,48"  # an odd width: the MP4 pads it to 82
FRAMES, FPS = 24, 24


def _module(name):
    try:
        return importlib.import_module(name)
    except ImportError:
        return None


PIL_IMAGE = _module("PIL.Image")
TIFFFILE = _module("tifffile")
IIO = _module("imageio.v3")
CV2 = _module("cv2")


def _lgtsim(*args):
    exe = os.environ.get("LGTSIM_EXE")
    if not exe:
        pytest.fail("LGTSIM_EXE is not set (run through ctest)")
    p = subprocess.run([exe, "-q", *map(str, args)], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    return p


@pytest.fixture(scope="module")
def scene():
    path = os.environ.get("LGTSIM_SCENE_DIR", "")
    if not os.path.exists(os.path.join(path, "im0.png")):
        pytest.fail(f"LGTSIM_SCENE_DIR={path!r} holds no Middlebury scene (run through ctest)")
    return ["--scene", path, "--depth-scale", "0.4", "--crop", CROP]


@pytest.fixture(scope="module")
def images(scene, tmp_path_factory):
    d = tmp_path_factory.mktemp("images")
    for ext in ("png", "jpg", "exr", "tif", "pfm", "npy"):
        _lgtsim("render", *scene, "--sphere", "1", "--pupil", "5", "-o", d / f"r.{ext}")
    return d


# Readers: (format) -> the pixels as float32 (H, W, 3) RGB for float formats,
# uint8 (H, W, 3) RGB for 8-bit ones.
def _pil(path):
    with PIL_IMAGE.open(path) as im:
        return np.asarray(im.convert("RGB") if im.mode not in ("RGB", "F") else im)


def _tifffile(path):
    return TIFFFILE.imread(path)


def _imageio(path):
    return IIO.imread(path)


def _opencv(path):
    a = CV2.imread(str(path), CV2.IMREAD_UNCHANGED)
    if a is None:
        raise OSError(f"cv2.imread returned None for {path}")
    return a[..., ::-1] if a.ndim == 3 else a  # BGR -> RGB


def _numpy(path):
    return np.load(path)


READERS = {"numpy": (None, _numpy), "PIL": (PIL_IMAGE, _pil), "tifffile": (TIFFFILE, _tifffile),
           "imageio": (IIO, _imageio), "OpenCV": (CV2, _opencv)}

# What docs/outputs.md says: the readers of each format. The others cannot.
READS = {
    "png": {"PIL", "imageio", "OpenCV"},
    "jpg": {"PIL", "imageio", "OpenCV"},
    "tif": {"tifffile", "imageio", "OpenCV"},
    "pfm": {"OpenCV"},
    "npy": {"numpy"},
    "exr": set(),
}
EXPECT_UNREADABLE = {  # format: the readers that the docs say fail on it
    "exr": {"PIL", "imageio", "OpenCV"},  # pip's OpenCV has OpenEXR off; imageio has no EXR plugin by default
    "tif": {"PIL"},  # PIL reads no 3-channel float TIFF
    "pfm": {"PIL", "imageio"},  # imageio's default plugin gives 8-bit values, not the floats
}


@pytest.mark.parametrize("ext", sorted(READS))
@pytest.mark.parametrize("reader", sorted(READERS))
def test_each_reader_reads_what_the_docs_say(images, ext, reader):
    module, read = READERS[reader]
    if module is None:
        pytest.skip(f"{reader} is not installed")
    path = images / f"r.{ext}"
    truth = np.load(images / "r.npy")  # linear float32, the values of every float format
    if reader in READS[ext]:
        a = np.asarray(read(path))
        assert a.shape == truth.shape, (reader, ext, a.shape)
        if ext in ("png", "jpg"):
            ref = _pil(images / f"r.{ext}") if PIL_IMAGE else a
            assert a.dtype == np.uint8
            # The same PNG bytes decode to the same pixels; JPEG decoders may
            # differ by a rounding step in their IDCT: at most 2 levels.
            assert np.abs(a.astype(int) - ref.astype(int)).max() <= (0 if ext == "png" else 2)
        else:
            assert a.dtype == np.float32, (reader, ext, a.dtype)
            assert np.array_equal(a, truth), f"{reader} reads {ext} with other values"
    elif reader in EXPECT_UNREADABLE.get(ext, set()):
        try:
            a = read(path)
        except Exception:  # noqa: BLE001 - any failure to read is what the docs say
            return
        a = np.asarray(a)
        assert not (a.shape == truth.shape and a.dtype == np.float32 and np.array_equal(a, truth)), (
            f"{reader} now reads .{ext}: update docs/outputs.md and this test")
    else:
        pytest.skip(f"{reader} is not a reader of .{ext}")


@pytest.fixture(scope="module")
def video(scene, tmp_path_factory):
    d = tmp_path_factory.mktemp("video")
    p = _lgtsim("animate", *scene, "--age", "20", "--accommodation-sweep", "--frames", FRAMES, "--fps", FPS,
                "-o", d / "v.mp4", "-o", d / "v.gif", "-o", d / "frames/")
    return d, p


@pytest.mark.skipif(CV2 is None, reason="OpenCV is not installed")
def test_mp4_decodes_at_the_asked_rate_padded_to_even(video):
    d, _ = video
    cap = CV2.VideoCapture(str(d / "v.mp4"))
    assert cap.isOpened()
    assert (cap.get(CV2.CAP_PROP_FRAME_WIDTH), cap.get(CV2.CAP_PROP_FRAME_HEIGHT)) == (82, 48)
    assert cap.get(CV2.CAP_PROP_FPS) == pytest.approx(FPS, abs=1e-6)
    n = 0
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        assert frame.shape == (48, 82, 3)
        n += 1
    assert n == FRAMES
    side = json.loads((d / "v.mp4.json").read_text())
    assert "padded to 82x48" in side["format"]
    # The padding repeats the last column: the first frame's last two columns
    # agree (to the codec's error) as the PNG frame's own last column.
    first = np.asarray(PIL_IMAGE.open(d / "frames" / "frame_00000.png")) if PIL_IMAGE else None
    if first is not None:
        cap = CV2.VideoCapture(str(d / "v.mp4"))
        ok, frame = cap.read()
        rgb = frame[..., ::-1].astype(int)
        assert np.abs(rgb[:, 81] - rgb[:, 80]).mean() < 4  # 4:2:0 and CRF blur a little


@pytest.mark.skipif(PIL_IMAGE is None, reason="PIL is not installed")
def test_gif_frames_sizes_and_rate(video):
    d, _ = video
    with PIL_IMAGE.open(d / "v.gif") as im:
        assert im.size == (81, 48) and im.n_frames == FRAMES
        durations = []
        for k in range(im.n_frames):
            im.seek(k)
            durations.append(im.info["duration"])
            assert "transparency" not in im.info, f"frame {k} has a transparent colour"
    # Whole centiseconds: 4 and 5 cs alternate so that 24 frames last 1 s.
    assert set(durations) <= {40, 50}
    assert sum(durations) == round(1000 * FRAMES / FPS)
    side = json.loads((d / "v.gif.json").read_text())
    assert side["format"].startswith("GIF") and side["fps"] == FPS


@pytest.mark.skipif(IIO is None, reason="imageio is not installed")
def test_gif_by_imageio_default_read(video):
    d, _ = video
    frames = IIO.imread(d / "v.gif")  # every frame in one mode, else this fails
    assert frames.shape == (FRAMES, 48, 81, 3)
    png = IIO.imread(d / "frames" / "frame_00005.png")
    # A GIF frame is the PNG frame through a 256-colour palette.
    assert np.abs(frames[5].astype(int) - png.astype(int)).mean() < 6


def test_png_frames_and_sidecars(video):
    d, _ = video
    names = sorted(os.listdir(d / "frames"))
    assert names == [f"frame_{k:05d}.png" for k in range(FRAMES)]
    for name in ("v.mp4.json", "v.gif.json", "frames.json"):
        side = json.loads((d / name).read_text())
        assert isinstance(side["fps"], (int, float)) and not isinstance(side["fps"], bool)
        assert isinstance(side["parameters"]["frames"], int)  # numbers as JSON numbers
        for i in side["inputs"]:
            assert os.path.samefile(d / i["path_from_sidecar"], i["path"])


def test_render_sidecar_numbers_and_relative_paths(images):
    side = json.loads((images / "r.png.json").read_text())
    assert side["parameters"]["sphere"] == 1 and side["parameters"]["pupil"] == 5
    assert side["parameters"]["depth-scale"] == 0.4
    assert side["parameters"]["crop"] == CROP
    for i in side["inputs"]:
        assert not os.path.isabs(i["path_from_sidecar"])
        assert os.path.samefile(images / i["path_from_sidecar"], i["path"])
