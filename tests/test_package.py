"""``build.py package`` makes extension zips that hold the add-on's runtime only (an allow-list) and
install into bpy, where the packaged engine renders a frame.  Offline: setup fetched the wheels."""
import os
import subprocess
import sys
import zipfile

import numpy as np
import pytest

from addon.devtools.images import read_exr

pytestmark = [pytest.mark.bpy, pytest.mark.slow]

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ADDON_RUNTIME = {"__init__.py", "_core.py", "engine.py", "export.py", "images.py", "materials.py", "passes.py",
                 "properties.py", "shader_nodes.py", "ui.py"}
CORE = {f"restir_gi_core/{f}" for f in os.listdir(os.path.join(ROOT, "restir_gi_core")) if f.endswith(".py")} | {
    "restir_gi_core/data/microfacet_tables.npz", "restir_gi_core/data/sheen_ltc.npz", "restir_gi_core/data/NOTICE.md"}
WHEEL_TAGS = {"linux_x64": "manylinux", "windows_x64": "win_amd64"}


def contents_problems(names: list, platform: str) -> list:
    """What is wrong with a zip's file list: anything outside the allow-list, anything missing."""
    files = [n for n in names if not n.endswith("/")]
    wheels = [n for n in files if n.startswith("wheels/")]
    rest = set(files) - set(wheels)
    allowed = {"blender_manifest.toml"} | ADDON_RUNTIME | CORE
    out = [f"not runtime: {n}" for n in sorted(rest - allowed)] + [f"missing: {n}" for n in sorted(allowed - rest)]
    if len(wheels) != 1 or not wheels[0].startswith("wheels/embreex-") or WHEEL_TAGS[platform] not in wheels[0]:
        out.append(f"wheels: {wheels} (want the one embreex wheel for {platform})")
    return out


def test_package_holds_the_runtime_only_and_renders(tmp_path):
    dist = tmp_path / "dist"
    r = subprocess.run([sys.executable, os.path.join(ROOT, "build.py"), "package", "--out", str(dist)], cwd=ROOT,
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout + r.stderr
    zips = {p: next(f for f in os.listdir(dist) if p in f and f.endswith(".zip")) for p in WHEEL_TAGS}
    for platform, z in zips.items():
        assert contents_problems(zipfile.ZipFile(dist / z).namelist(), platform) == [], z
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path / "user"))
    out = tmp_path / "out"
    out.mkdir()
    p = subprocess.run([os.path.join(ROOT, ".venv", "bin", "python"),
                        os.path.join(ROOT, "tests", "blender_scripts", "install_and_render.py"),
                        str(dist / zips["linux_x64"]), str(out)], cwd=str(tmp_path), env=env, capture_output=True,
                       text=True, timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "bl_ext.user_default.restir_gi.restir_gi_core" in p.stdout   # the packaged core, not the checkout's
    exr = [f for f in os.listdir(out) if f.endswith(".exr")]
    img = read_exr(str(out / exr[0]))["Combined"]
    assert img.shape == (24, 32, 4) and np.isfinite(img).all() and img[..., :3].mean() > 0


def test_the_allow_list_check_sees_extra_and_missing_files():
    """Negative control: a zip that also ships a dev tool, lacks a runtime module, or bundles numpy."""
    good = ["blender_manifest.toml", *ADDON_RUNTIME, *CORE, "wheels/embreex-4.4.0.post1-cp311-cp311-win_amd64.whl"]
    assert contents_problems(good, "windows_x64") == []
    assert contents_problems(good + ["devtools/study/__main__.py"], "windows_x64") == ["not runtime: devtools/study/__main__.py"]
    assert contents_problems([n for n in good if n != "engine.py"], "windows_x64") == ["missing: engine.py"]
    assert contents_problems(good + ["wheels/numpy-1.26.4-cp311-cp311-win_amd64.whl"], "windows_x64")
