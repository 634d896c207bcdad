"""The README's figure: the scene as it is, beside how a -2 D myope and an
astigmat (0.00 -2.00 x 180) see it, rendered by the Python package. Written
by scripts/run-demo.sh to out/before_after.png (docs/images/ holds a copy).

    before_after.py SCENE_DIR OUT.png"""
import sys

import numpy as np

import lgtsim

scene_dir, out = sys.argv[1], sys.argv[2]
scene = lgtsim.load_scene(scene_dir)  # 2 to 5 m away
r = lgtsim.Renderer(scene)
panels = [scene.color,
          r.render(lgtsim.Eye(rx="-2.00", pupil=6)),             # a -2 D myope: sharp at 0.5 m, the scene lies beyond
          r.render(lgtsim.Eye(rx="0.00 -2.00 x 180", pupil=6))]  # an astigmat: vertical lines blur, horizontal stay
h, w = panels[0].shape[:2]
y, x, ch, cw = h // 8, w // 6, h * 5 // 8, w * 2 // 3  # the motorcycle's middle
gap = np.ones((ch, 6, 3), np.float32)
row = [p[y:y + ch, x:x + cw] for p in panels]
image = np.concatenate([row[0], gap, row[1], gap, row[2]], axis=1)
image = image.reshape(ch // 2, 2, image.shape[1] // 2, 2, 3).mean(axis=(1, 3)).astype(np.float32)  # half size
lgtsim.write_image(out, np.ascontiguousarray(image), sidecar=False)
print(f"before_after: {image.shape[1]}x{image.shape[0]} -> {out}")
