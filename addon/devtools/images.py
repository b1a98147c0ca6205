"""Images as files and numbers: OpenEXR reading and writing, and the one relMSE every comparison uses.

Blender writes the render passes itself (a multilayer EXR per frame); this module only reads them
back and writes the study's reference images.
"""
from __future__ import annotations

import numpy as np
import OpenEXR

_CHANNEL_ORDER = ("R", "G", "B", "A", "X", "Y", "Z", "V")


def rel_mse(img, ref) -> float:
    """relMSE := mean((img - ref)^2) / mean(ref^2) over all pixels and the RGB channels."""
    img = np.asarray(img, np.float64)[..., :3]
    ref = np.asarray(ref, np.float64)[..., :3]
    return float(np.mean((img - ref) ** 2) / np.mean(ref ** 2))


def read_exr(path: str) -> dict:
    """An EXR as {pass name: (H, W, C) float32}, top row first.  A multilayer render gives its passes
    ('Combined' RGBA, 'Depth', 'Normal', ...) and, when the compositor ran, 'Composite' (its
    output); a plain image gives 'RGBA', 'RGB' or 'Y'."""
    out = {}
    with OpenEXR.File(path, separate_channels=True) as f:
        for part in f.parts:
            groups = {}
            for name, ch in part.channels.items():
                base, _, comp = name.rpartition(".")
                groups.setdefault(base, {})[comp] = ch.pixels
            for base, comps in groups.items():
                name = base.split(".")[-1] if base else "".join(c for c in _CHANNEL_ORDER if c in comps) or "Y"
                if base.split(".")[0] == "Composite":
                    name = "Composite"
                order = [c for c in _CHANNEL_ORDER if c in comps] or sorted(comps)
                out[name] = np.stack([np.asarray(comps[c], np.float32) for c in order], axis=-1)
    return out


def write_exr(path: str, img: np.ndarray):
    """(H, W, 4) as RGBA, (H, W, 3) as RGB, (H, W) or (H, W, 1) as Y; float32, ZIP compressed."""
    a = np.ascontiguousarray(img, np.float32)
    if a.ndim == 3 and a.shape[-1] in (3, 4):
        chans = {"RGBA" if a.shape[-1] == 4 else "RGB": a}
    else:
        chans = {"Y": a.reshape(a.shape[:2])}
    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}, chans).write(path)
