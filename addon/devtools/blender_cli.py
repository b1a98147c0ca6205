"""``python3 build.py blender ARGS``: Blender's own command line, for the arguments a render farm
passes, run in the project's bpy (Blender as a Python module has no command line of its own).

It lets the farm job templates (``farm_job.py``) run unchanged on a machine without a Blender
installation: the same arguments go to real Blender on a farm (``blender -b file.blend -E RESTIR_GI
... -a``) and to this locally.  As in Blender, arguments act in the order given: a .blend path
opens the file, ``--python-expr`` runs then, ``-s``/``-e`` set the range, ``-a`` and ``-f`` render.
Rendering prints Blender's own ``Saved: '<file>'`` line per written frame (what a Flamenco worker
parses for progress).  The exit status is non-zero when a frame failed, so a farm retries the task.

Supported: -b/--background, a .blend file, -S/--scene, -E/--engine, --python-expr, -P/--python, -o/--render-output,
-F/--render-format, -x/--use-extension, -s/--frame-start, -e/--frame-end, -j/--frame-jump,
-a/--render-anim, -f/--render-frame (N, A..B, comma lists), and, ignored as here they change nothing,
-y/--enable-autoexec, -Y/--disable-autoexec, --factory-startup, -noaudio, --log-level N.
Everything after ``--`` is left to scripts (sys.argv), as in Blender.
"""
from __future__ import annotations

import runpy
import sys

import bpy

from .. import engine
from .harness import ensure_addon

NO_OPS = {"-b", "--background", "-y", "--enable-autoexec", "-Y", "--disable-autoexec", "--factory-startup",
          "-noaudio"}
WITH_VALUE = {"-E", "--engine", "--python-expr", "-P", "--python", "-o", "--render-output", "-F",
              "--render-format", "-S", "--scene", "-x", "--use-extension", "-s", "--frame-start", "-e", "--frame-end", "-j",
              "--frame-jump", "-f", "--render-frame", "--log-level"}
MULTILAYER = {"OPEN_EXR_MULTILAYER"}
FRAME_SETTINGS = {"-s": "frame_start", "--frame-start": "frame_start", "-e": "frame_end", "--frame-end": "frame_end",
                  "-j": "frame_step", "--frame-jump": "frame_step"}


class CommandLineError(Exception):
    pass


def frame_ranges(text: str) -> list:
    """Blender's -f syntax: "5", "1..8", "1,3,5..8" -> [(first, last), ...] in the given order."""
    out = []
    for part in text.split(","):
        a, sep, b = part.strip().partition("..")
        try:
            first = int(a)
            last = int(b) if sep else first
        except ValueError:
            raise CommandLineError(f"-f: not a frame or frame range: {part.strip()!r}") from None
        if last < first:
            raise CommandLineError(f"-f: {last} is before {first}")
        out.append((first, last))
    return out


def render_range(first: int, last: int):
    """Render frames first..last as one animation (Blender's -f renders each range this way, so the
    ReSTIR history carries across its frames), writing each frame to the output path."""
    sc = bpy.context.scene
    keep = sc.frame_start, sc.frame_end
    sc.frame_start, sc.frame_end = first, last
    try:
        render_animation()
    finally:
        sc.frame_start, sc.frame_end = keep


def render_animation():
    before = len(engine.FRAME_STATS)
    errors = len(engine.LAST_ERRORS)
    sc = bpy.context.scene
    try:
        bpy.ops.render.render(animation=True)
    except RuntimeError as e:
        raise CommandLineError(str(e).strip().removeprefix("Error: ")) from None
    if len(engine.LAST_ERRORS) > errors:
        raise CommandLineError(engine.LAST_ERRORS[-1])
    expected = len(range(sc.frame_start, sc.frame_end + 1, sc.frame_step))
    if sc.render.engine == "RESTIR_GI" and len(engine.FRAME_STATS) - before != expected:
        raise CommandLineError(f"only {len(engine.FRAME_STATS) - before} of {expected} frames rendered")


def set_format(fmt: str):
    s = bpy.context.scene.render.image_settings
    if hasattr(s, "media_type"):      # Blender 5.0 gates file_format on it; 4.2 has none
        s.media_type = "MULTI_LAYER_IMAGE" if fmt in MULTILAYER else "IMAGE"
    try:
        s.file_format = fmt
    except TypeError:
        raise CommandLineError(f"-F: unknown render format {fmt!r}") from None


def run(argv: list) -> int:
    ensure_addon()
    i = 0
    while i < len(argv):
        arg = argv[i]
        if arg == "--":
            break
        if arg in WITH_VALUE:
            if i + 1 >= len(argv):
                raise CommandLineError(f"{arg} needs a value")
            value = argv[i + 1]
            i += 2
        else:
            value = None
            i += 1
        sc = bpy.context.scene
        if arg in NO_OPS or arg == "--log-level":
            continue
        if value is None and arg.endswith(".blend"):
            try:
                bpy.ops.wm.open_mainfile(filepath=arg)
            except RuntimeError as e:
                raise CommandLineError(f"cannot open {arg}: {str(e).strip()}") from None
        elif arg in ("-S", "--scene"):
            if value not in bpy.data.scenes:
                raise CommandLineError(f"--scene: no scene named {value!r}")
            if value != sc.name:
                bpy.context.window.scene = bpy.data.scenes[value]
        elif arg in ("-E", "--engine"):
            try:
                sc.render.engine = value
            except TypeError:
                raise CommandLineError(f"-E: unknown render engine {value!r}") from None
        elif arg == "--python-expr":
            exec(compile(value, "<python-expr>", "exec"), {"__name__": "__main__", "bpy": bpy})
        elif arg in ("-P", "--python"):
            runpy.run_path(value, run_name="__main__")
        elif arg in ("-o", "--render-output"):
            sc.render.filepath = value
        elif arg in ("-F", "--render-format"):
            set_format(value)
        elif arg in ("-x", "--use-extension"):
            sc.render.use_file_extension = value not in ("0", "false", "False")
        elif arg in ("-s", "--frame-start", "-e", "--frame-end", "-j", "--frame-jump"):
            try:
                n = int(value)
            except ValueError:
                raise CommandLineError(f"{arg} needs a whole number (got {value!r})") from None
            setattr(sc, FRAME_SETTINGS[arg], n)
        elif arg in ("-a", "--render-anim"):
            render_animation()
        elif arg in ("-f", "--render-frame"):
            for first, last in frame_ranges(value):
                render_range(first, last)
        else:
            raise CommandLineError(f"unknown argument {arg!r} (this stand-in for Blender's command line "
                                   "knows the arguments a render farm passes; see build.py blender -h)")
    return 0


def main(argv: list) -> int:
    try:
        rc = run(argv)
    except CommandLineError as e:
        print(f"Error: {e}", file=sys.stderr)
        rc = 1
    sys.stdout.flush()
    return rc


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
