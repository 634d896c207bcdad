"""Defocus against a renderer we did not write: Mitsuba 3's thin-lens camera.

A plane at d = 1 m that emits a random texture (texels about 1.1 px, so the
image has detail at every scale the blur touches) fills the view of a
96 x 96 camera. lgtsim's scene is Mitsuba's own pinhole image of the plane
(256 spp, box filter) with the depth d at every pixel; the eye focuses at F
(sphere = 1 / F, the paper's sign), its pupil A is twice Mitsuba's aperture
radius. A thin lens focused at F and an eye focused at F both spread a point
of the plane over a disc of angular diameter A |1/d - 1/F| (optics-model.md;
for the thin lens it is exact across a fronto-parallel plane), so each of
lgtsim's methods must equal Mitsuba's thin-lens render up to Mitsuba's noise.

The noise is measured, not assumed: two Mitsuba renders with independent
seeds differ by MSE 2 s^2, so their mean carries s^2 / 2 = MSE / 4. What is
left of MSE(lgtsim, mean) after that is lgtsim's error: its bias PSNR
(10 log10(1 / bias MSE); the texture lies in 0..1) is what the tests bound,
on the pixels that the border rule cannot reach (blur radius + 2 px in).
"""

import numpy as np
import pytest

import lgtsim
import thin_lens  # tests/reference/thin_lens.py; scripts/install-deps.sh installs Mitsuba 3: without it this fails

CAMERA = thin_lens.Camera(96, 20.0)
DISTANCE_M = 1.0
# (pupil mm, defocus D): blur diameters 0.54, 3, 10 and 30 px at f = 272 px.
CASES = [(4.0, 0.5), (4.0, 2.755), (6.0, 6.12), (8.0, 13.78)]
# Room for a 30 px blur beyond the view.
PLANE = {"plane": thin_lens.plane(DISTANCE_M, DISTANCE_M * np.tan(np.radians(CAMERA.fov_deg / 2)) * 1.5,
                                  thin_lens.texture(7))}


@pytest.fixture(scope="module")
def sharp():
    return CAMERA.render(PLANE, 256, 0)


def _render_all(sharp, pupil_mm, defocus_D):
    focus_m = 1 / (1 / DISTANCE_M + defocus_D)
    m1, m2 = (CAMERA.render(PLANE, 256, seed, focus_m, pupil_mm) for seed in (1, 2))
    size = CAMERA.size
    scene = lgtsim.Scene(sharp.astype(np.float32), np.full((size, size), DISTANCE_M, np.float32), CAMERA.focal_px)
    eye = lgtsim.Eye(sphere=1 / focus_m, pupil=pupil_mm)
    blur_px = CAMERA.focal_px * pupil_mm * 1e-3 * defocus_D
    margin = int(np.ceil(blur_px / 2)) + 2
    inner = np.zeros((size, size), bool)
    inner[margin:size - margin, margin:size - margin] = True
    images = {"footprint": lgtsim.render(scene, eye), "tree": lgtsim.render(scene, eye, gather="tree"),
              "trace": lgtsim.trace(scene, eye, spp=1024), "input": sharp}
    psnr = {name: thin_lens.bias_psnr(image, m1, m2, inner)[0] for name, image in images.items()}
    noise = thin_lens.bias_psnr(sharp, m1, m2, inner)[1]
    print(f"\n[ mitsuba ] blur {blur_px:.2f} px: bias PSNR footprint {psnr['footprint']:.1f} dB, tree (317 rays) "
          f"{psnr['tree']:.1f}, trace (1024 spp) {psnr['trace']:.1f}; the unblurred input {psnr['input']:.1f}; "
          f"Mitsuba's noise {noise:.1f} dB")
    return psnr


@pytest.fixture(scope="module")
def scores(sharp):
    return {case: _render_all(sharp, *case) for case in CASES}


# The default, the footprint gather. From 3 px it must clear issue 11's
# 40 dB (measured 40.0, 49.3, 56.7 dB at 3, 10, 30 px). Under a pixel of
# blur, on a texture with detail at the pixel's scale, no pixel image can
# get near that: the unblurred input itself scores 35.3 dB, and what the
# pixels do not hold cannot be recovered. There the default must beat the
# input by 1.5 dB (measured 38.0 against 35.3, +2.7; the estimate's scatter
# is under 0.5 dB): the sub-pixel blur is applied, and in the right amount
# (issue 11: "a blur of 0.5-1 px changes the image"). Before level-0 beams
# were scaled for the interpolation's spread (MatchAxisSpread in
# lgt/footprint_rays.cpp) the default scored 31.0 and 37.0 dB at 0.54
# and 3 px: worse than no blur at all, and short of 40.
@pytest.mark.parametrize("case", CASES, ids=["0.5px", "3px", "10px", "30px"])
def test_default_equals_a_thin_lens(scores, case):
    psnr = scores[case]
    if case == CASES[0]:
        assert psnr["footprint"] >= psnr["input"] + 1.5
    else:
        assert psnr["footprint"] >= 40


# The ray tracer samples the same disc continuously, with nearest pixels: from
# 3 px it clears 40 dB (measured 41.9-51.7); under a pixel its rays all land in
# their own pixel and it returns the input (the plane model's rounding). The
# paper's tree of 317 rays: measured 40.6-42.7 dB from 3 px, bounded by its
# lattice; 38 dB leaves room for Mitsuba's noise estimate.
@pytest.mark.parametrize("case", CASES[1:], ids=["3px", "10px", "30px"])
def test_trace_and_tree_equal_a_thin_lens(scores, case):
    psnr = scores[case]
    assert psnr["trace"] >= 40
    assert psnr["tree"] >= 38
