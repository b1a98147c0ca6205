"""Render the Cycles references the agreement tests compare against (tests/test_cycles_agreement.py).

    .venv/bin/python tests/references/make_cycles_references.py [scene ...]

Cycles runs with denoising, adaptive sampling, clamps, light threshold and Filter Glossy off, a 1 px
box filter and every bounce limit equal to ours (addon/devtools/harness.configure_cycles).  Each reference
is written as <scene>.exr (Combined RGBA) with <scene>.json recording how it was made.
"""
import json
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(os.path.dirname(HERE)))     # the checkout's root: addon.devtools

import bpy  # noqa: E402

from addon.devtools import harness as bh  # noqa: E402
from addon.devtools.images import write_exr  # noqa: E402

# scene: (width, height, frame, bounces, cycles samples)
REFERENCES = {
    "cornell_box": (48, 48, 1, 4, 16384),
    "sun_room": (64, 36, 1, 4, 16384),
    "animation": (64, 36, 5, 4, 16384),
    "light_types": (64, 36, 1, 2, 16384),
    "features": (64, 36, 8, 6, 16384),
    "many_lights": (64, 36, 5, 4, 16384),
}


def main(names):
    for name in names or REFERENCES:
        w, h, frame, bounces, spp = REFERENCES[name]
        sc = bh.open_scene(name)
        sc.render.resolution_x, sc.render.resolution_y = w, h
        bh.configure_cycles(sc, spp, bounces, seed=1)
        t0 = time.time()
        img = bh.render_still(sc, frame=frame)["Combined"]
        write_exr(os.path.join(HERE, f"{name}.exr"), img)
        meta = {"scene": name, "width": w, "height": h, "frame": frame, "max_bounces": bounces, "samples": spp,
                "seed": 1, "renderer": f"Cycles (bpy {bpy.app.version_string}), CPU",
                "seconds": round(time.time() - t0, 1)}
        with open(os.path.join(HERE, f"{name}.json"), "w") as f:
            json.dump(meta, f, indent=1)
        print(name, meta)


if __name__ == "__main__":
    main(sys.argv[1:])
