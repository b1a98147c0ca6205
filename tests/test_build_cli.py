"""The front door: ``python3 build.py render`` end to end, and its errors for bad input."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

pytestmark = [pytest.mark.bpy, pytest.mark.slow]

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def build(*args, timeout=600):
    return subprocess.run([sys.executable, os.path.join(ROOT, "build.py"), *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout)


def test_render_writes_exrs_and_stats(tmp_path):
    r = build("render", "--integrator", "pt", "--frames", "2-3", "--resolution", "32x18", "--samples", "2", "--seed", "4",
              "--bounces", "2", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert sorted(f for f in os.listdir(tmp_path) if f.endswith(".exr")) == ["frame_0002.exr", "frame_0003.exr"]
    with open(tmp_path / "stats.json") as f:
        stats = json.load(f)
    assert stats["settings"]["samples"] == 2 and stats["settings"]["max_bounces"] == 2
    assert stats["settings"]["width"] == 32 and stats["settings"]["seed"] == 4
    frames = stats["frames"]
    assert [f["frame"] for f in frames] == [2, 3]
    for f in frames:
        assert f["seconds"] > 0 and f["export_seconds"] >= 0 and f["rays"] > 0 and f["nonfinite"] == 0
        assert "path_tracing" in f["stages"] and "emitter_sampling" in f["effects"]
    from addon.devtools.images import read_exr
    img = read_exr(str(tmp_path / "frame_0002.exr"))
    assert img["Combined"].shape == (18, 32, 4)


@pytest.mark.parametrize("args,message", [
    (["render", "missing.blend"], "not found"),
    (["render", "--frames", "5-2"], "before the start"),
    (["render", "--frames", "x"], "A-B"),
    (["render", "--resolution", "0x10"], "between 1 and"),
    (["render", "--resolution", "big"], "WxH"),
    (["render", "--samples", "0"], "at least 1"),
    (["render", "--neighbours", "-1"], "0 or more"),
    (["render", "--out", "/proc/x"], "cannot create the output folder"),
    (["render", "--preview", "sheet.jpg"], "must name a .png"),
    (["versions", "3.6.0"], "not a checked version"),
])
def test_bad_input_is_one_clear_line(args, message):
    r = build(*args, timeout=60)
    assert r.returncode != 0
    assert message in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_the_default_render_is_restir_gi_across_the_frames(tmp_path):
    """Without options, the bundled animation renders with ReSTIR GI and reuses across its frames;
    --preview tiles the frames into one PNG through the scene's colour management."""
    r = build("render", "--frames", "1-3", "--resolution", "32x18", "--out", str(tmp_path / "out"),
              "--preview", str(tmp_path / "sheet.png"))
    assert r.returncode == 0, r.stderr
    with open(tmp_path / "out" / "stats.json") as f:
        stats = json.load(f)
    assert stats["settings"]["integrator"] == "restir" and stats["settings"]["samples"] == 1
    assert [f["reused_temporal"] > 0 for f in stats["frames"]] == [False, True, True]
    import matplotlib.image
    sheet = matplotlib.image.imread(str(tmp_path / "sheet.png"))
    assert sheet.shape[:2] == (9, 48) and 0.02 < sheet[..., :3].mean() < 0.98     # 3 tiles of 16x9


def test_restir_render_reuses_across_frames(tmp_path):
    r = build("render", "--integrator", "restir", "--frames", "1-3", "--resolution", "32x18", "--samples", "1",
              "--spatial-passes", "1", "--neighbours", "4", "--m-cap", "10", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    with open(tmp_path / "stats.json") as f:
        stats = json.load(f)
    assert stats["settings"]["integrator"] == "restir" and stats["settings"]["restir_m_cap"] == 10
    frames = stats["frames"]
    assert frames[0]["reused_temporal"] == 0 and frames[2]["reused_temporal"] > 0
    assert "temporal_reuse" in frames[2]["effects"] and "temporal_reuse" not in frames[0]["effects"]
    assert "restir_initial" in frames[2]["stages"] and "spatial_reuse" in frames[2]["stages"]


def test_render_denoise_writes_the_denoised_frames(tmp_path):
    """--denoise: each EXR holds the noisy Combined, the Denoising Data passes and the denoised
    Composite, which is smoother (less pixel-to-pixel variation) and keeps the image's level.  The
    path tracer at 1 spp gives it a noisy input whatever ReSTIR's defaults are."""
    r = build("render", "--integrator", "pt", "--frames", "1-1", "--resolution", "64x36", "--samples", "1", "--denoise",
              "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    from addon.devtools.images import read_exr
    img = read_exr(str(tmp_path / "frame_0001.exr"))
    noisy, denoised = img["Combined"][..., :3], img["Composite"][..., :3]
    assert {"Denoising Normal", "Denoising Albedo"} <= set(img)
    assert np.isfinite(denoised).all()

    def roughness(a):
        return float(np.abs(np.diff(a, axis=1)).mean() + np.abs(np.diff(a, axis=0)).mean())
    assert roughness(denoised) < 0.5 * roughness(noisy)
    assert abs(denoised.mean() / noisy.mean() - 1) < 0.1
