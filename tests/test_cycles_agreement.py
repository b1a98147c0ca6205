"""Our path tracer against Cycles at high spp on every bundled scene.

References: tests/references/<scene>.exr, made by make_cycles_references.py (Cycles with denoising,
adaptive sampling, clamps, light threshold and Filter Glossy off, box filter 1 px, the same
bounces).  The gate: relMSE := mean((img - ref)^2) / mean(ref^2) <= 1 %, and each channel's image
mean within 1 % of Cycles'.
"""
import json
import math
import os

import numpy as np
import pytest

from addon.devtools import harness as bh
from addon.devtools.images import read_exr, rel_mse

pytestmark = pytest.mark.bpy

SAMPLES = int(os.environ.get("RESTIR_GI_AGREEMENT_SPP", "512"))
REFS = sorted(f[:-5] for f in os.listdir(bh.REFERENCES_DIR) if f.endswith(".json"))


def reference(name):
    with open(os.path.join(bh.REFERENCES_DIR, name + ".json")) as f:
        meta = json.load(f)
    return meta, read_exr(os.path.join(bh.REFERENCES_DIR, name + ".exr"))["RGBA"].astype(np.float64)


def render_like_reference(name, meta):
    """Our path tracer on the reference's scene, frame, size and bounces, through the add-on."""
    sc = bh.open_scene(name)
    sc.render.resolution_x, sc.render.resolution_y = meta["width"], meta["height"]
    sc.restir_gi.samples = SAMPLES
    sc.restir_gi.max_bounces = meta["max_bounces"]
    sc.restir_gi.integrator = "PT"
    sc.restir_gi.seed = 11
    return bh.render_still(sc, frame=meta["frame"])["Combined"].astype(np.float64)


def gate(img, ref):
    """(relMSE, channel mean ratios, what fails the gate)."""
    rel = rel_mse(img, ref)
    means = img[..., :3].mean(axis=(0, 1)) / ref[..., :3].mean(axis=(0, 1))
    fails = ([f"relMSE {rel:.4f} > 0.01"] if rel > 0.01 else []) + [
        f"channel {c} mean ratio {m:.4f}" for c, m in zip("RGB", means) if abs(m - 1) > 0.01]
    return rel, means, fails


def test_every_scene_has_a_reference():
    scenes = sorted(f[:-6] for f in os.listdir(bh.SCENES_DIR) if f.endswith(".blend"))
    assert REFS == scenes


@pytest.mark.slow
@pytest.mark.parametrize("name", REFS)
def test_path_tracer_agrees_with_cycles(name):
    meta, ref = reference(name)
    rel, means, fails = gate(render_like_reference(name, meta), ref)
    print(f"{name}: relMSE {rel:.5f}, channel mean ratios {np.round(means, 4).tolist()}")
    assert fails == []


@pytest.mark.slow
@pytest.mark.parametrize("scale,caught_by", [(1.03, "mean ratio"), (math.pi / 4, "relMSE")])
def test_the_gate_rejects_a_light_unit_error(monkeypatch, scale, caught_by):
    """Negative control: the Cornell box rendered the same way with its area light exported 3 % too
    bright (caught by the channel means), or in the pi/4 units of Blender before 4.0 (caught by
    relMSE as well)."""
    from addon import export
    true_strength = export.light_strength
    monkeypatch.setattr(export, "light_strength", lambda light: tuple(scale * c for c in true_strength(light)))
    meta, ref = reference("cornell_box")
    _rel, _means, fails = gate(render_like_reference("cornell_box", meta), ref)
    assert any(caught_by in f for f in fails), fails
