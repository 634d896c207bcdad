"""lgtsim from Python: simulated myopic, hyperopic and astigmatic vision of RGB-D scenes.

Images come back as numpy float32 in linear light. ``Scene`` takes colour as
uint8/uint16 (sRGB-encoded, as imread gives it) or float (linear, or
color_space="srgb") and depth as the CLI's scene options say. ``Eye`` and
``RenderOptions`` have one keyword per CLI flag (``vertex_mm`` for
``--vertex-mm``; ``fields()`` lists them), made from the table the CLI's flags
come from and checked by the same code, so a value means the same and is
refused with the same message (``ValueError``). Results equal the CLI's bit
for bit.

    import lgtsim
    scene = lgtsim.load_scene("data/motorcycle", depth_scale=0.4)
    r = lgtsim.Renderer(scene)                  # or Renderer(color, depth, focal_px=...)
    img = r.render(lgtsim.Eye(sphere=0.5, pupil=4))
    lgtsim.write_image("myope.png", img)
"""
from __future__ import annotations

import json
import os
import warnings
from typing import Optional, Union

import numpy as np

from ._lgtsim import Eye, RenderOptions, Scene, __version__, fields, read_image, read_raw, set_threads
from . import _lgtsim
from .batch import batch, jobs as batch_jobs

__all__ = ["Eye", "RenderOptions", "fields", "Scene", "Renderer", "load_scene", "render", "trace", "layered", "psf", "compare", "calibrate",
           "read_image", "read_raw", "write_image", "set_threads", "batch", "batch_jobs", "__version__"]


def write_image(path: Union[str, os.PathLike], image: np.ndarray, encode_srgb: bool = True,
                metadata: Optional[dict] = None, sidecar: bool = True) -> None:
    """Writes an image (H, W[, 3]) atomically. Float arrays are linear light: 8/16-bit formats get them
    sRGB-encoded (unless encode_srgb=False). Integer arrays (uint8, uint16) are written as given, as the
    encoded values they hold (an 8-bit file stores uint8 values unchanged). Like ``lgtsim render``, it writes
    PATH.json beside it (unless sidecar=False): lgtsim's version, the time, and ``metadata`` (a
    JSON-serialisable dict, e.g. the eye) under "metadata"; the same JSON goes into the image's own metadata
    (not JPEG's)."""
    text = "" if metadata is None else json.dumps(metadata, allow_nan=False)
    image = np.asarray(image)
    if image.dtype == np.uint8 or image.dtype == np.uint16:
        image = image.astype(np.float32) / np.float32(np.iinfo(image.dtype).max)
        encode_srgb = False
    elif not np.issubdtype(image.dtype, np.floating):
        raise ValueError(f"write_image: expected a float, uint8 or uint16 array, got {image.dtype}")
    _lgtsim._write_image(os.fspath(path), np.ascontiguousarray(image, dtype=np.float32), encode_srgb, text,
                         sidecar)


def _flags(**options) -> list[str]:
    """Keyword options as CLI flags: focal_px=1000 -> ['--focal-px', '1000']; None is left out."""
    out: list[str] = []
    for key, value in options.items():
        if value is None or value is False:
            continue
        flag = "--" + key.replace("_", "-")
        if value is True:
            out.append(flag)
        elif isinstance(value, (list, tuple)):  # a repeated flag: depth_anchor=["10,20,1.5", "300,40,4"]
            for v in value:
                out += [flag, str(v)]
        elif isinstance(value, float):
            out += [flag, repr(value)]  # shortest round-trip text: the same double as the CLI reads
        else:
            out += [flag, str(value)]
    return out


def load_scene(scene: Optional[str] = None, **options) -> Scene:
    """Loads a scene as ``lgtsim render`` does: a Middlebury folder, or color=..., depth=... files
    with the scene options (depth_units, depth_scale, focal_px, hfov, invalid_depth, upscale, ...)."""
    return _lgtsim._load_scene(_flags(scene=scene, **options))


def _as_scene(scene_or_color, depth=None, focal_px=None) -> Scene:
    if isinstance(scene_or_color, Scene):
        if depth is not None or focal_px is not None:
            raise ValueError("give a Scene, or color, depth and focal_px, not both")
        return scene_or_color
    if depth is None or focal_px is None:
        raise ValueError("give a Scene, or color (H, W, 3), depth (H, W) in metres and focal_px (lgtsim.Scene "
                         "takes the other depth sources and focal-length forms)")
    return Scene(scene_or_color, depth, float(focal_px))


class Renderer:
    """A scene held across frames: ``render(eye)`` renders it as ``lgtsim render`` would.

    Render options (the CLI's): planes, rays, gather ("footprint" or "tree"),
    lattice, plane_merge, border ("clamp", "mirror", "crop"), mix, crop.
    """

    def __init__(self, scene_or_color, depth=None, *, focal_px=None, **render_options):
        self._r = _lgtsim._Renderer(_as_scene(scene_or_color, depth, focal_px), RenderOptions(**render_options))

    def render(self, eye: Eye, *, lca: bool = False, diffraction: bool = False) -> np.ndarray:
        """The view through ``eye``: float32 (H, W, 3) linear RGB (the GIL is released meanwhile).
        ``lca`` and ``diffraction`` are the CLI's --lca and --diffraction."""
        return self._r.render(eye, lca, diffraction)

    @property
    def scene(self) -> Scene:
        return self._r.scene

    @property
    def stats(self) -> dict:
        """The last render's counts and timings (build_ms, gather_ms, rays, planes, ...), as ``--stats``, and
        under "eye" the eye as resolved (pupil_mm, accommodation_D, the focus plan, warnings)."""
        return self._r.stats()


def render(scene_or_color, eye: Eye, depth=None, *, focal_px=None, lca: bool = False, diffraction: bool = False,
           **render_options):
    """One frame: ``Renderer(...).render(eye)``."""
    return Renderer(scene_or_color, depth, focal_px=focal_px, **render_options).render(eye, lca=lca,
                                                                                      diffraction=diffraction)


def trace(scene: Scene, eye: Eye, *, spp: int = 256, sampling: str = "stratified", seed: int = 1,
          method: str = "packet16", reconstruction: str = "nearest", plane_merge: Optional[float] = None,
          match_spread: bool = False, lattice: Union[int, str, None] = None, **render_options) -> np.ndarray:
    """The Embree ray tracer over the scene's plane stack, as ``lgtsim trace``.

    ``reconstruction``, ``plane_merge``, ``match_spread`` and ``lattice`` are trace's --reconstruction,
    --plane-merge, --match-spread and --lattice: ``reconstruction="linear", plane_merge=0.5,
    match_spread=True`` traces the default render's model (``lattice=N`` that of ``render --lattice N``).
    Render options: planes, rays, mix, crop (not the gather's)."""
    model = _flags(reconstruction=reconstruction, plane_merge=plane_merge, match_spread=match_spread,
                   lattice=lattice)
    return _lgtsim._trace(scene, eye, RenderOptions(**render_options), model, spp, sampling, seed, method)


def layered(scene: Scene, eye: Eye, *, rays: int = 0, **render_options) -> np.ndarray:
    """The layered-convolution baseline (each plane blurred alone, composited front to back), as ``lgtsim bench``
    runs it: ``rays`` pupil rays for its kernels (0: the tree's --rays auto count, at most 20,000). Render
    options: planes, mix (not the gather's)."""
    return _lgtsim._layered(scene, eye, RenderOptions(**render_options), rays)


def psf(eye: Eye, diopters: float, focal_px: float, *, size: int = 0, gather: str = "footprint",
        rays: int = 314, lattice: int = 0) -> np.ndarray:
    """The image (H, W) of a point at ``diopters`` (1 / distance in m), as ``lgtsim psf --normalize sum`` (energy 1), without --lca."""
    return _lgtsim._psf(eye, float(diopters), float(focal_px), size, gather, rays, lattice)


def compare(a: np.ndarray, b: np.ndarray) -> dict:
    """SSIM and PSNR of two linear images after 8-bit sRGB encoding, as ``lgtsim compare --json``."""
    return _lgtsim._compare(np.ascontiguousarray(a, dtype=np.float32), np.ascontiguousarray(b, dtype=np.float32))


def calibrate(reference: Union[str, os.PathLike], capture: Union[str, os.PathLike], *, lens: str,
              **options) -> dict:
    """Fits a trial lens from photographs of a chart without it (``reference``) and through it
    (``capture``), as ``lgtsim calibrate``: ``lens`` is the nominal "S C AXIS", the other options are
    the command's flags as keywords (layout, distance, camera, aperture_mm, focal_px,
    camera_scale_tolerance, exposure_ratio, tilt, strict, center, vertex_guess, jpeg_systematics).

    Returns the fit as the dict ``lgtsim calibrate --json`` writes, key for key and value for value:
    vertex_distance_mm (and _std_mm), magnification, gain, refractive_index, corrections (what
    Table 2 applies), converged, warnings, ... The warnings are also issued with ``warnings.warn``.
    """
    flags = _flags(reference=os.fspath(reference), capture=os.fspath(capture), lens=lens,
                   **{k: (os.fspath(v) if isinstance(v, os.PathLike) else v) for k, v in options.items()})
    result = _lgtsim._calibrate(flags)
    for w in result.get("warnings", []):
        warnings.warn(f"lgtsim.calibrate: {w}", stacklevel=2)
    return result
