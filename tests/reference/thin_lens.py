"""Mitsuba 3 scenes for the thin-lens references (scalar_rgb): emitting,
textured rectangles facing a camera at the origin that looks down -z, and
the renders lgtsim is compared with. Used by test_mitsuba_defocus.py and
reports/thin_lens_edges.py.

The planes emit their texture (nearest texels, raw linear values), so the
image is the texture itself with no shading; the box pixel filter makes each
pixel the average radiance over its square, as a sensor integrates it.
"""
import numpy as np
import mitsuba as mi

mi.set_variant("scalar_rgb")
T = mi.ScalarTransform4f


def texture(seed, shape=(128, 128), floor=0.0):
    """Random linear radiance in floor..1, squared for a skewed, photo-like histogram."""
    rng = np.random.default_rng(seed)
    return (floor + (1 - floor) * rng.random((*shape, 3)) ** 2).astype(np.float32)


def plane(distance_m, half_m, tex, x_range=None):
    """A rectangle at z = -distance facing the camera, |x|, |y| <= half (or x in x_range)."""
    x0, x1 = x_range if x_range else (-half_m, half_m)
    to_world = T().translate([(x0 + x1) / 2, 0, -distance_m]) @ T().scale([(x1 - x0) / 2, half_m, 1])
    radiance = {"type": "bitmap", "bitmap": mi.Bitmap(tex), "filter_type": "nearest", "raw": True}
    return {"type": "rectangle", "to_world": to_world, "emitter": {"type": "area", "radiance": radiance}}


class Camera:
    """A square image of `size` px and horizontal field `fov_deg`: f_px = size / 2 / tan(fov / 2)."""

    def __init__(self, size, fov_deg):
        self.size, self.fov_deg = size, fov_deg
        self.focal_px = size / 2 / np.tan(np.radians(fov_deg / 2))

    def _sensor(self, spp, seed, focus_m, aperture_m):
        sensor = {"type": "perspective" if focus_m is None else "thinlens", "fov": self.fov_deg, "fov_axis": "x",
                  "to_world": T().look_at(origin=[0, 0, 0], target=[0, 0, -1], up=[0, 1, 0]),
                  "film": {"type": "hdrfilm", "width": self.size, "height": self.size, "rfilter": {"type": "box"},
                           "pixel_format": "rgb"},
                  "sampler": {"type": "stratified", "sample_count": spp, "seed": seed}}
        if focus_m is not None:
            sensor.update(focus_distance=focus_m, aperture_radius=aperture_m)
        return sensor

    def render(self, shapes, spp, seed, focus_m=None, pupil_mm=None):
        """The pinhole image (focus_m None) or the thin lens's, aperture diameter pupil_mm, (H, W, 3) float64."""
        scene = {"type": "scene", "integrator": {"type": "direct"},
                 "sensor": self._sensor(spp, seed, focus_m, None if pupil_mm is None else pupil_mm / 2e3), **shapes}
        return np.array(mi.render(mi.load_dict(scene), spp=spp), dtype=np.float64)

    def distance(self, shapes, spp=16):
        """Distance along each pixel's rays to the first surface, averaged over the pixel (Mitsuba's depth AOV)."""
        scene = {"type": "scene", "integrator": {"type": "aov", "aovs": "dd.y:depth"},
                 "sensor": self._sensor(spp, 0, None, None), **shapes}
        return np.array(mi.render(mi.load_dict(scene), spp=spp), dtype=np.float64)[..., 0]


def bias_psnr(image, m1, m2, mask):
    """lgtsim's error against two independent Mitsuba renders m1, m2, Mitsuba's noise subtracted.

    m1 - m2 has variance 2 s^2, so their mean carries MSE(m1, m2) / 4; the rest of MSE(image, mean) is the
    image's own error. Returns (bias PSNR, noise PSNR) in dB for values in 0..1, over the True pixels of mask."""
    mean = (m1 + m2) / 2
    noise = np.mean((m1[mask] - m2[mask]) ** 2) / 4
    bias = max(np.mean((image[mask] - mean[mask]) ** 2) - noise, 1e-12)
    return 10 * np.log10(1 / bias), 10 * np.log10(1 / noise)
