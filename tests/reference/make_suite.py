"""Renders the thin-lens reference suite (suite.py) with Mitsuba 3 and writes
tests/reference/data/suite.npz: each scene's pinhole image and depth labels
(lgtsim's input) and, for each (scene, blur, focus), the central window of
two thin-lens renders with independent seeds (1 and 2; the noise floor).

  python3 tests/reference/make_suite.py [--spp 1024] [--parts DIR] [--out PATH]

Seeds are fixed, so a run reproduces the file (Mitsuba 3.9.1, scalar_rgb).
About 40 minutes on 2 busy cores at 1024 spp; --parts keeps each render as it is
made, so an interrupted run resumes."""
import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import suite  # noqa: E402
import thin_lens  # noqa: E402  (sets Mitsuba's scalar_rgb variant)

mi, T = thin_lens.mi, thin_lens.T
FOV_DEG = float(np.degrees(2 * np.arctan(suite.SIZE / 2 / suite.FOCAL_PX)))
INPUT_SPP = 1024
NEAR_CLIP_M = 0.01  # Mitsuba's default
COVER = 1.15  # planes cover this many times the input's field, beyond any window pixel's blur
# Textures: (seed, texels across the plane's width, floor). Texels about 1.07 px, 0.4 px on "fine".
TEX = {"plane": (7, 224, 0.0), "fine": (11, 600, 0.0), "far": (7, 224, 0.0), "near": (8, 112, 0.3),
       "card": (8, 48, 0.3), "slant": (9, 224, 0.0)}


def texture(name, rows=None):
    seed, n, floor = TEX[name]
    return thin_lens.texture(seed, (rows or n, n), floor)


def rect(z, u0, u1, v0, v1, tex):
    """An emitting rectangle at depth z facing the camera, spanning tangents u0..u1 (x), v0..v1 (y)."""
    to_world = T().translate([z * (u0 + u1) / 2, z * (v0 + v1) / 2, -z]) @ T().scale(
        [z * (u1 - u0) / 2, z * (v1 - v0) / 2, 1])
    radiance = {"type": "bitmap", "bitmap": mi.Bitmap(tex), "filter_type": "nearest", "raw": True}
    return {"type": "rectangle", "to_world": to_world, "emitter": {"type": "area", "radiance": radiance}}


def slanted(d_right, tex):
    """The slanted plane 1/z = p + q u (suite.slant_diopters), covering COVER times the input's field."""
    p, q = 1.5 * d_right, -0.5 * d_right / suite.U_EDGE
    n = np.array([-q, 0.0, p]) / np.hypot(p, q)  # faces the camera
    theta = np.degrees(np.arctan2(n[0], n[2]))
    centre = np.array([0.0, 0.0, -1 / p])
    axis = np.array([n[2], 0.0, -n[0]])  # the rectangle's local x after the rotation about y
    edge = suite.U_EDGE * COVER
    s = [np.dot(np.array([u / (p + q * u), 0, -1 / (p + q * u)]) - centre, axis) for u in (-edge, edge)]
    half_x = max(abs(s[0]), abs(s[1]))
    half_y = edge / (p - q * edge) * 1.0 + edge / (p + q * edge)  # the far side's half-height, and to spare
    to_world = T().translate(centre.tolist()) @ T().rotate([0, 1, 0], float(theta)) @ T().scale([half_x, half_y, 1])
    radiance = {"type": "bitmap", "bitmap": mi.Bitmap(tex), "filter_type": "nearest", "raw": True}
    return {"type": "rectangle", "to_world": to_world, "emitter": {"type": "area", "radiance": radiance}}


def shapes(scene, g):
    """Mitsuba shapes for `scene` at dioptric geometry g (suite.case_geometry at REF_PUPIL_MM)."""
    e = suite.U_EDGE * COVER
    if scene in ("plane", "fine"):
        return {"p": rect(1 / g["plane_D"], -e, e, -e, e, texture(scene))}
    if scene == "halves":
        return {"far": rect(1 / g["far_D"], -e, e, -e, e, texture("far")),
                "near": rect(1 / g["near_D"], -e, 0.0, -e, e, texture("near", 224))}
    if scene == "card":
        c0, c1 = ((np.array(suite.CARD) - suite.SIZE / 2) / suite.FOCAL_PX).tolist()
        return {"far": rect(1 / g["far_D"], -e, e, -e, e, texture("far")),
                "card": rect(1 / g["near_D"], c0, c1, c0, c1, texture("card"))}
    return {"slant": slanted(g["right_D"], texture("slant", 160))}


def sensor(spp, seed, focus_m=None, aperture_radius_m=None, crop=False):
    film = {"type": "hdrfilm", "width": suite.SIZE, "height": suite.SIZE, "rfilter": {"type": "box"},
            "pixel_format": "rgb"}
    if crop:
        film.update(crop_offset_x=suite.OFFSET, crop_offset_y=suite.OFFSET, crop_width=suite.WINDOW,
                    crop_height=suite.WINDOW)
    s = {"type": "perspective" if focus_m is None else "thinlens", "fov": FOV_DEG, "fov_axis": "x",
         "to_world": T().look_at(origin=[0, 0, 0], target=[0, 0, -1], up=[0, 1, 0]), "film": film,
         "sampler": {"type": "stratified", "sample_count": spp, "seed": seed}}
    if focus_m is not None:
        s.update(focus_distance=focus_m, aperture_radius=aperture_radius_m)
    return s


def render(shp, integrator, sens, spp):
    scene = {"type": "scene", "integrator": integrator, "sensor": sens, **shp}
    return np.array(mi.render(mi.load_dict(scene), spp=spp), dtype=np.float64)


def z_depth(shp):
    """Mitsuba's depth AOV as z at each pixel's centre: the AOV is the distance along the ray from the sensor's
    near clip plane (z = NEAR_CLIP_M), averaged over the pixel."""
    dist = render(shp, {"type": "aov", "aovs": "dd.y:depth"}, sensor(64, 0), 64)[..., 0]
    u = suite.pixel_u()
    return dist / np.sqrt(1 + u[None, :] ** 2 + u[:, None] ** 2) + NEAR_CLIP_M


def world_geometry(scene, blur, focus):
    """The Mitsuba world for a reference: (geometry, aperture radius m, focus distance m). Slant's world is
    scaled to d_right = 1 D (distances and aperture by one factor: the same image)."""
    g = suite.case_geometry(scene, blur, focus, suite.REF_PUPIL_MM)
    radius, k = suite.REF_PUPIL_MM / 2e3, 1.0
    if scene == "slant":
        k = g["right_D"]
        g = {"right_D": 1.0, "focus_D": g["focus_D"] / k}
    return g, radius * k, 1 / g["focus_D"]


def check_input(scene, data):
    """Mitsuba's own depth of the input world must be the depth lgtsim is given (labels, or the ramp)."""
    c = dict(scene=scene, blur_px=10.0, focus="near", pupil_mm=suite.REF_PUPIL_MM, eye="myope")
    g, _, _ = world_geometry(scene, 10.0, "near")
    z = z_depth(shapes(scene, g))
    if scene in ("halves", "card"):
        near = z < (1 / g["near_D"] + 1 / g["far_D"]) / 2
        data[f"{scene}_near"] = near
    if scene == "slant":
        want = 1 / suite.slant_diopters(suite.pixel_u(), g["right_D"])[None, :].repeat(suite.SIZE, 0)
    else:
        want = suite.depth_m(c, data)
    err = np.max(np.abs(z / want - 1))
    print(f"{scene}: Mitsuba's depth against lgtsim's input depth: max relative difference {err:.2e}")
    if err > 2e-3:
        raise SystemExit(f"{scene}: the input depth does not match Mitsuba's scene ({err:.2e})")
    return shapes(scene, g)


def cached(parts, key, make):
    path = os.path.join(parts, key + ".npy")
    if os.path.exists(path):
        return np.load(path)
    t0 = time.time()
    a = make()
    np.save(path, a)
    print(f"  {key}: {time.time() - t0:.1f} s", flush=True)
    return a


def to_u16(a):
    """12-bit codes: the rounding (RMS 7e-5, 83 dB) is far below Mitsuba's noise (44-50 dB) and, being independent
    between the two seeds, is counted in the noise that is subtracted; 16 bits would add 20 % to the file."""
    return np.round(np.clip(a, 0, 1) * suite.CODE_SCALE).astype(np.uint16)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--spp", type=int, default=1024, help="thin-lens samples per pixel [1024]")
    parser.add_argument("--parts", default="/tmp/lgtsim_suite_parts", help="where each render is kept")
    parser.add_argument("--out", default=suite.DATA)
    args = parser.parse_args()
    os.makedirs(args.parts, exist_ok=True)
    data = {}
    for scene in suite.SCENES:
        shp = check_input(scene, data)
        data[f"{scene}_input"] = to_u16(cached(args.parts, f"{scene}_input",
                                                lambda: render(shp, {"type": "direct"}, sensor(INPUT_SPP, 0),
                                                               INPUT_SPP)))
    for scene, blur, focus in suite.ref_cases():
        g, radius, focus_m = world_geometry(scene, blur, focus)
        shp = shapes(scene, g)
        key = suite.ref_key(scene, blur, focus)
        for seed in (1, 2):
            data[f"{key}_s{seed}"] = to_u16(cached(
                args.parts, f"{key}_s{seed}_{args.spp}",
                lambda: render(shp, {"type": "direct"}, sensor(args.spp, seed, focus_m, radius, True), args.spp)))
    data["meta"] = np.array([args.spp, INPUT_SPP, suite.SIZE, suite.WINDOW, suite.FOCAL_PX])
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    np.savez_compressed(args.out, **data)
    print(f"wrote {args.out}: {os.path.getsize(args.out) / 1e6:.2f} MB")


if __name__ == "__main__":
    main()
