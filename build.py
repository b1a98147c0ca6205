#!/usr/bin/env python3
"""The project's front door (standard library only).

    python3 build.py setup      create or update .venv with the pinned requirements
    python3 build.py test       setup, then the whole pytest suite
    python3 build.py render     render a .blend through the add-on (default: the bundled animation)
    python3 build.py package    build the Blender extension zips into dist/
    python3 build.py scenes     regenerate blend_scenes/*.blend
    python3 build.py benchmark  ReSTIR GI speed per stage, and equal-time error against path tracing
    python3 build.py study      accuracy versus time for every method (plots, tables, CSV)

Run any command with -h for its options.
"""
from __future__ import annotations

import argparse
import glob
import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
import venv

ROOT = os.path.dirname(os.path.abspath(__file__))
VENV = os.path.join(ROOT, ".venv")
REQUIREMENTS = os.path.join(ROOT, "requirements.txt")
STAMP = os.path.join(VENV, ".requirements.sha256")
DEFAULT_SCENE = os.path.join(ROOT, "blend_scenes", "animation.blend")
PYTHON_VERSION = (3, 11)  # bpy 5.0.1 wheels exist for CPython 3.11 only
# (Blender platform, pip --platform tags) for the extension wheels; embreex has no macOS wheel.
PLATFORMS = (("linux-x64", ["manylinux_2_28_x86_64"]), ("windows-x64", ["win_amd64"]))
EXTENSION_WHEELS = ("embreex==4.4.0.post1", "OpenEXR==3.5.3")


class UsageError(Exception):
    pass


def venv_python() -> str:
    return os.path.join(VENV, "Scripts" if os.name == "nt" else "bin", "python")


def run(cmd, **kw) -> int:
    return subprocess.call(cmd, cwd=kw.pop("cwd", ROOT), **kw)


# -- setup -------------------------------------------------------------------------------------
def cmd_setup(_args=None) -> int:
    if sys.version_info[:2] != PYTHON_VERSION:
        print(f"error: Python {PYTHON_VERSION[0]}.{PYTHON_VERSION[1]} is required (bpy 5.0.1 has wheels for it "
              f"only); this is {sys.version.split()[0]}", file=sys.stderr)
        return 2
    with open(REQUIREMENTS, "rb") as f:
        want = hashlib.sha256(f.read()).hexdigest()
    if os.path.exists(STAMP) and os.path.exists(venv_python()):
        with open(STAMP) as f:
            if f.read().strip() == want:
                return 0
    if not os.path.exists(venv_python()):
        print("setup: creating .venv")
        venv.EnvBuilder(with_pip=True).create(VENV)
    print("setup: installing pinned requirements")
    rc = run([venv_python(), "-m", "pip", "install", "--disable-pip-version-check", "-q", "-r", REQUIREMENTS])
    if rc != 0:
        print("error: pip install failed", file=sys.stderr)
        return rc
    with open(STAMP, "w") as f:
        f.write(want)
    return 0


# -- test --------------------------------------------------------------------------------------
def cmd_test(args) -> int:
    rc = cmd_setup()
    if rc:
        return rc
    rc = run([venv_python(), "-m", "pytest", "tests", *args.pytest_args])
    if rc == 5:
        print("error: pytest collected no tests", file=sys.stderr)
        return 1
    return rc


# -- render ------------------------------------------------------------------------------------
def parse_frames(text: str):
    m = re.fullmatch(r"\s*(-?\d+)\s*(?:-\s*(-?\d+)\s*)?", text or "")
    if not m:
        raise UsageError(f"--frames must look like A-B or A (got {text!r})")
    a = int(m.group(1))
    b = int(m.group(2)) if m.group(2) is not None else a
    if b < a:
        raise UsageError(f"--frames: the end frame {b} is before the start frame {a}")
    if b - a > 100000:
        raise UsageError("--frames: the range is too long")
    return a, b


def parse_resolution(text: str):
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text or "")
    if not m:
        raise UsageError(f"--resolution must look like WxH, e.g. 640x360 (got {text!r})")
    w, h = int(m.group(1)), int(m.group(2))
    if not (1 <= w <= 16384 and 1 <= h <= 16384):
        raise UsageError(f"--resolution: width and height must be between 1 and 16384 (got {w}x{h})")
    return w, h


def render_job(args) -> dict:
    scene = os.path.abspath(args.scene or DEFAULT_SCENE)
    if not os.path.isfile(scene):
        raise UsageError(f"scene file not found: {scene}")
    if not scene.endswith(".blend"):
        raise UsageError(f"not a .blend file: {scene}")
    job = {"scene": scene, "out": os.path.abspath(args.out)}
    if args.frames is not None:
        job["frames"] = parse_frames(args.frames)
    if args.resolution is not None:
        job["resolution"] = parse_resolution(args.resolution)
    for name in ("samples", "seed", "bounces"):
        v = getattr(args, name)
        if v is not None:
            if v < (1 if name == "samples" else 0):
                raise UsageError(f"--{name} must be {'at least 1' if name == 'samples' else '0 or more'} (got {v})")
            job[name] = v
    if args.integrator is not None:
        job["integrator"] = args.integrator
    restir = {}
    if args.temporal is not None:
        restir["use_temporal"] = args.temporal
    for flag, prop, lo in (("spatial_passes", "spatial_passes", 0), ("neighbours", "neighbours", 0),
                           ("m_cap", "m_cap", 1), ("warmup", "warmup_frames", 0), ("refresh_period", "refresh_period", 1),
                           ("direct_samples", "direct_samples", 1)):
        v = getattr(args, flag)
        if v is not None:
            if v < lo:
                raise UsageError(f"--{flag.replace('_', '-')} must be {lo} or more (got {v})")
            restir[prop] = v
    if args.biased:
        restir["unbiased"] = False
    if args.refresh is not None:
        restir["refresh"] = args.refresh.upper()
    if args.history_dir is not None:
        restir["history_dir"] = os.path.abspath(args.history_dir)
    if restir:
        job["restir"] = restir
    return job


def cmd_render(args) -> int:
    try:
        job = render_job(args)
    except UsageError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    rc = cmd_setup()
    if rc:
        return rc
    return run([venv_python(), "-m", "addon.batch_render", json.dumps(job)])


# -- package -----------------------------------------------------------------------------------
def blender_ext_tool() -> str:
    """Blender's own extension builder (bl_pkg/cli/blender_ext.py), shipped inside the bpy wheel."""
    site = subprocess.check_output([venv_python(), "-c", "import sysconfig; print(sysconfig.get_paths()['platlib'])"],
                                   cwd=ROOT, text=True).strip()
    found = glob.glob(os.path.join(site, "bpy", "*", "scripts", "addons_core", "bl_pkg", "cli", "blender_ext.py"))
    if not found:
        raise FileNotFoundError("blender_ext.py not found in the bpy wheel")
    return found[0]


def stage_extension(stage: str) -> list:
    """Copy the add-on, the core and the platform wheels into stage/; return the wheel paths."""
    if os.path.exists(stage):
        shutil.rmtree(stage)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    shutil.copytree(os.path.join(ROOT, "addon"), stage, ignore=ignore)
    shutil.copytree(os.path.join(ROOT, "restir_gi_core"), os.path.join(stage, "restir_gi_core"), ignore=ignore)
    wheel_dir = os.path.join(ROOT, "build", "wheels")
    os.makedirs(wheel_dir, exist_ok=True)
    for _name, tags in PLATFORMS:
        for req in EXTENSION_WHEELS:
            cmd = [venv_python(), "-m", "pip", "download", "--disable-pip-version-check", "-q", "--no-deps",
                   "--only-binary=:all:", "--python-version", "3.11", "-d", wheel_dir, req]
            for t in tags:
                cmd += ["--platform", t]
            if run(cmd) != 0:
                raise RuntimeError(f"could not download {req} for {tags}")
    os.makedirs(os.path.join(stage, "wheels"))
    wheels = []
    for f in sorted(os.listdir(wheel_dir)):
        if f.endswith(".whl") and any(f.lower().startswith(r.split("==")[0].lower() + "-" + r.split("==")[1])
                                      for r in EXTENSION_WHEELS):
            shutil.copy(os.path.join(wheel_dir, f), os.path.join(stage, "wheels", f))
            wheels.append("./wheels/" + f)
    manifest = os.path.join(stage, "blender_manifest.toml")
    with open(manifest) as f:
        text = f.read()
    plats = ", ".join(f'"{p}"' for p, _ in PLATFORMS)
    text = text.replace("platforms = []", f"platforms = [{plats}]")
    text = text.replace("wheels = []", "wheels = [\n" + "".join(f'  "{w}",\n' for w in wheels) + "]")
    with open(manifest, "w") as f:
        f.write(text)
    return wheels


def cmd_package(_args) -> int:
    rc = cmd_setup()
    if rc:
        return rc
    stage = os.path.join(ROOT, "build", "extension", "restir_gi")
    try:
        stage_extension(stage)
    except (RuntimeError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    dist = os.path.join(ROOT, "dist")
    os.makedirs(dist, exist_ok=True)
    try:
        tool = blender_ext_tool()
    except (FileNotFoundError, subprocess.CalledProcessError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    rc = run([venv_python(), tool, "build", "--source-dir", stage, "--output-dir", dist, "--split-platforms"])
    if rc == 0:
        print("packages:", ", ".join(sorted(f for f in os.listdir(dist) if f.endswith(".zip"))))
    return rc


def cmd_benchmark(args) -> int:
    rc = cmd_setup()
    if rc:
        return rc
    return run([venv_python(), "-m", "addon.benchmark", *args.pytest_args])


def cmd_study(args) -> int:
    rc = cmd_setup()
    if rc:
        return rc
    return run([venv_python(), "-m", "addon.study", *args.pytest_args])


def cmd_scenes(_args) -> int:
    rc = cmd_setup()
    if rc:
        return rc
    return run([venv_python(), os.path.join(ROOT, "blend_scenes", "make_scenes.py")])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="build.py", description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="command", required=True)
    sub.add_parser("setup", help="create or update .venv").set_defaults(fn=cmd_setup)
    t = sub.add_parser("test", help="run the test suite (extra arguments go to pytest)")
    t.set_defaults(fn=cmd_test)
    r = sub.add_parser("render", help="render a .blend through the add-on")
    r.add_argument("scene", nargs="?", help="a .blend file (default: blend_scenes/animation.blend)")
    r.add_argument("--frames", help="frame range A-B (default: the scene's range)")
    r.add_argument("--resolution", help="WxH (default: the scene's, at 100%%)")
    r.add_argument("--samples", type=int)
    r.add_argument("--seed", type=int)
    r.add_argument("--bounces", type=int, help="max bounces")
    r.add_argument("--integrator", choices=("pt", "restir"))
    g = r.add_argument_group("ReSTIR GI (with --integrator restir)")
    g.add_argument("--temporal", dest="temporal", action="store_true", default=None, help="temporal reuse on (default)")
    g.add_argument("--no-temporal", dest="temporal", action="store_false", help="temporal reuse off")
    g.add_argument("--spatial-passes", type=int)
    g.add_argument("--neighbours", type=int)
    g.add_argument("--m-cap", type=int, help="temporal confidence cap (default 20)")
    g.add_argument("--biased", action="store_true", help="1/M normalisation without visibility rays")
    g.add_argument("--direct-samples", type=int, help="camera paths per chain for direct light, one light sample each (default 4)")
    g.add_argument("--refresh", choices=("every_frame", "every_n", "never"))
    g.add_argument("--refresh-period", type=int)
    g.add_argument("--warmup", type=int, help="frames rendered before the first one to build history")
    g.add_argument("--history-dir", help="keep reservoir history on disk here (resume interrupted renders)")
    r.add_argument("--out", default=os.path.join(ROOT, "out"), help="output directory (default: out/)")
    r.set_defaults(fn=cmd_render)
    sub.add_parser("package", help="build the extension zips into dist/").set_defaults(fn=cmd_package)
    sub.add_parser("scenes", help="regenerate blend_scenes/*.blend").set_defaults(fn=cmd_scenes)
    sub.add_parser("study", help="accuracy versus time: plots and tables into docs/study/ "
                                 "(options: build.py study --help)", add_help=False).set_defaults(fn=cmd_study)
    sub.add_parser("benchmark", help="ReSTIR GI frame time per stage and equal-time relMSE vs path tracing "
                                     "(options: build.py benchmark --help)", add_help=False).set_defaults(fn=cmd_benchmark)
    args, extra = ap.parse_known_args(argv)
    if extra and args.command not in ("test", "benchmark", "study"):
        ap.error(f"unrecognized arguments: {' '.join(extra)}")
    args.pytest_args = extra
    return args.fn(args)


if __name__ == "__main__":
    sys.exit(main())
