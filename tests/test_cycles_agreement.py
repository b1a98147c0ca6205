"""Our path tracer against Cycles at high spp on every Diffuse/Emission bundled scene.

References: tests/references/<scene>.exr, made by make_cycles_references.py (Cycles with denoising,
adaptive sampling, clamps and Filter Glossy off, box filter 1 px, same bounces).  Gate (issue):
relMSE := mean((img - ref)^2) / mean(ref^2) <= 1 %, and each channel's image mean within 1 %.
"""
import json
import os

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

import blender_harness as bh  # noqa: E402

SAMPLES = int(os.environ.get("RESTIR_GI_AGREEMENT_SPP", "512"))
REFS = sorted(f[:-5] for f in os.listdir(bh.REFERENCES_DIR) if f.endswith(".json"))


def read_reference(name):
    import OpenEXR
    with open(os.path.join(bh.REFERENCES_DIR, name + ".json")) as f:
        meta = json.load(f)
    with OpenEXR.File(os.path.join(bh.REFERENCES_DIR, name + ".exr")) as f:
        rgba = np.asarray(f.channels()["RGBA"].pixels, np.float64)
    return meta, rgba


def test_every_scene_has_a_reference():
    scenes = sorted(f[:-6] for f in os.listdir(bh.SCENES_DIR) if f.endswith(".blend"))
    assert REFS == scenes


@pytest.mark.parametrize("name", REFS)
def test_path_tracer_agrees_with_cycles(name):
    meta, ref = read_reference(name)
    sc = bh.open_scene(name)
    sc.render.resolution_x, sc.render.resolution_y = meta["width"], meta["height"]
    sc.restir_gi.samples = SAMPLES
    sc.restir_gi.max_bounces = meta["max_bounces"]
    sc.restir_gi.integrator = "PT"
    sc.restir_gi.seed = 11
    img = bh.render_still(sc, frame=meta["frame"])["Combined"].astype(np.float64)
    rel = bh.rel_mse(img, ref)
    means = img[..., :3].mean(axis=(0, 1)) / ref[..., :3].mean(axis=(0, 1))
    print(f"{name}: relMSE {rel:.5f}, channel mean ratios {np.round(means, 4).tolist()}")
    assert rel <= 0.01
    assert np.all(np.abs(means - 1) <= 0.01)


def test_agreement_check_detects_a_unit_error():
    """Negative control: a 3 % brighter image fails the channel-mean gate (pre-4.0 area units would be
    a factor of pi / 4 off, far beyond it)."""
    meta, ref = read_reference(REFS[0])
    bright = ref * 1.03
    assert np.any(np.abs(bright[..., :3].mean(axis=(0, 1)) / ref[..., :3].mean(axis=(0, 1)) - 1) > 0.01)
    assert bh.rel_mse(ref * np.pi / 4, ref) > 0.01
