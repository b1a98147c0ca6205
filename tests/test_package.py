"""``build.py package`` makes an extension zip that installs into bpy and renders a frame."""
import os
import subprocess
import sys
import zipfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_package_installs_and_renders(tmp_path):
    r = subprocess.run([sys.executable, os.path.join(ROOT, "build.py"), "package"], cwd=ROOT, capture_output=True,
                       text=True, timeout=900)
    assert r.returncode == 0, r.stdout + r.stderr
    zips = sorted(f for f in os.listdir(os.path.join(ROOT, "dist")) if f.endswith(".zip"))
    assert any("linux_x64" in z for z in zips) and any("windows_x64" in z for z in zips)
    linux = os.path.join(ROOT, "dist", [z for z in zips if "linux_x64" in z][0])
    names = zipfile.ZipFile(linux).namelist()
    assert "blender_manifest.toml" in names and "restir_gi_core/renderer.py" in names
    assert any(n.startswith("wheels/embreex") for n in names) and not any("numpy" in n for n in names)
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path / "user"))
    out = tmp_path / "out"
    out.mkdir()
    venv_python = os.path.join(ROOT, ".venv", "bin", "python")
    p = subprocess.run([venv_python, os.path.join(ROOT, "tests", "blender_scripts", "install_and_render.py"), linux,
                        str(out)], cwd=str(tmp_path), env=env, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "bl_ext.user_default.restir_gi.restir_gi_core" in p.stdout   # the packaged core, not the checkout's
    mean = float([l for l in p.stdout.splitlines() if l.startswith("RENDERED")][0].split()[1])
    assert mean > 0
