"""``python3 build.py blender ARGS``: Blender's own command line, for the arguments a render farm
passes, run in the project's bpy (Blender as a Python module has no command line of its own).

It lets the farm job templates (``farm_job.py``) run unchanged on a machine without a Blender
installation: the same arguments go to real Blender on a farm (``blender -b file.blend -E RESTIR_GI
... -a``) and to this locally.  As in Blender, arguments act in the order given: a .blend path
opens the file, ``--python-expr`` runs then, ``-s``/``-e`` set the range, ``-a`` and ``-f`` render.
Rendering prints Blender's own ``Saved: '<file>'`` line per written frame (what a Flamenco worker
parses for progress).

Exit status, as Blender's: a frame the engine fails does not change it (the farm templates check the
engine's record after rendering, farm_job.TASK_CHECK); an error in --python-expr or -P ends the
run with the code of --python-exit-code when it was given, and is only printed otherwise.  Stricter
than Blender: a malformed argument (an unknown option, a bad frame range, a missing file) ends the
run with an error instead of being skipped, and relative frames (+N, -N) are not supported.

Supported: -b/--background, a .blend file, -S/--scene, -E/--engine, --python-exit-code, --python-expr,
-P/--python, -o/--render-output, -F/--render-format, -x/--use-extension, -s/--frame-start,
-e/--frame-end, -j/--frame-jump, -a/--render-anim, -f/--render-frame (N, A..B, comma lists; each
frame rendered, whatever -j says, as Blender does), and, ignored as here they change nothing,
-y/--enable-autoexec, -Y/--disable-autoexec, --factory-startup, -noaudio, --log-level N.
Everything after ``--`` is left to scripts (sys.argv holds the whole command line), as in Blender.
"""
from __future__ import annotations

import runpy
import sys
import traceback

import bpy

from .harness import ensure_addon

NO_OPS = {"-b", "--background", "-y", "--enable-autoexec", "-Y", "--disable-autoexec", "--factory-startup",
          "-noaudio"}
WITH_VALUE = {"-E", "--engine", "--python-expr", "-P", "--python", "-o", "--render-output", "-F",
              "--render-format", "-S", "--scene", "-x", "--use-extension", "-s", "--frame-start", "-e", "--frame-end", "-j",
              "--frame-jump", "-f", "--render-frame", "--log-level", "--python-exit-code"}
MULTILAYER = {"OPEN_EXR_MULTILAYER"}
FRAME_SETTINGS = {"-s": "frame_start", "--frame-start": "frame_start", "-e": "frame_end", "--frame-end": "frame_end",
                  "-j": "frame_step", "--frame-jump": "frame_step"}


class CommandLineError(Exception):
    pass


def _frame(text: str, arg: str) -> int:
    text = text.strip()
    if text[:1] in "+-":
        raise CommandLineError(f"{arg}: relative frames (+N, -N) are not supported here (got {text!r})")
    try:
        return int(text)
    except ValueError:
        raise CommandLineError(f"{arg}: not a frame number: {text!r}") from None


def frame_ranges(text: str) -> list:
    """Blender's -f syntax: "5", "1..8", "1,3,5..8" -> [(first, last), ...] in the given order."""
    out = []
    for part in text.split(","):
        a, sep, b = part.strip().partition("..")
        first = _frame(a, "-f")
        last = _frame(b, "-f") if sep else first
        if last < first:
            raise CommandLineError(f"-f: {last} is before {first}")
        out.append((first, last))
    return out


def render_range(first: int, last: int):
    """Render frames first..last as one animation (Blender's -f renders each range this way, so the
    ReSTIR history carries across its frames), writing each frame to the output path."""
    sc = bpy.context.scene
    keep = sc.frame_start, sc.frame_end, sc.frame_step
    sc.frame_start, sc.frame_end, sc.frame_step = first, last, 1
    try:
        render_animation()
    finally:
        sc.frame_start, sc.frame_end, sc.frame_step = keep


def render_animation():
    """Render the scene's frame range.  A failure is printed and the run goes on, as in Blender."""
    try:
        bpy.ops.render.render(animation=True)
    except RuntimeError as e:
        print(f"Error: {str(e).strip().removeprefix('Error: ')}", file=sys.stderr)


def set_format(fmt: str):
    s = bpy.context.scene.render.image_settings
    if hasattr(s, "media_type"):      # Blender 5.0 gates file_format on it; 4.2 has none
        s.media_type = "MULTI_LAYER_IMAGE" if fmt in MULTILAYER else "IMAGE"
    try:
        s.file_format = fmt
    except TypeError:
        raise CommandLineError(f"-F: unknown render format {fmt!r}") from None


def run_python(code_or_path: str, is_file: bool, argv: list, exit_code):
    """--python-expr / -P: the code sees Blender's whole command line in sys.argv.  An error is
    printed; with --python-exit-code it ends the run (CommandLineError carries the code)."""
    keep = sys.argv
    sys.argv = ["blender", *argv]
    try:
        if is_file:
            runpy.run_path(code_or_path, run_name="__main__")
        else:
            exec(compile(code_or_path, "<python-expr>", "exec"), {"__name__": "__main__", "bpy": bpy})
    except Exception:
        traceback.print_exc()
        if exit_code:
            raise PythonExit(exit_code) from None
    finally:
        sys.argv = keep


class PythonExit(Exception):
    pass


def run(argv: list) -> int:
    ensure_addon()
    exit_code = 0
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
        elif arg == "--python-exit-code":
            try:
                exit_code = int(value)
            except ValueError:
                raise CommandLineError(f"--python-exit-code needs a number (got {value!r})") from None
        elif arg == "--python-expr":
            run_python(value, False, argv, exit_code)
        elif arg in ("-P", "--python"):
            run_python(value, True, argv, exit_code)
        elif arg in ("-o", "--render-output"):
            sc.render.filepath = value
        elif arg in ("-F", "--render-format"):
            set_format(value)
        elif arg in ("-x", "--use-extension"):
            sc.render.use_file_extension = value not in ("0", "false", "False")
        elif arg in ("-s", "--frame-start", "-e", "--frame-end", "-j", "--frame-jump"):
            setattr(sc, FRAME_SETTINGS[arg], _frame(value, arg))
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
    except PythonExit as e:
        rc = e.args[0]
    sys.stdout.flush()
    return rc


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
