"""``python3 build.py farm-job openjd|flamenco``: render-farm jobs that keep ReSTIR's temporal reuse.

Both split the frames as ``restir_gi_core.chunk_plan`` does -- balanced chunks of at most N frames,
never across a gap -- and give every task W warm-up frames (the engine's *Warm-up Frames*: rendered
before the chunk, without output) and an optional shared history folder.

* ``openjd``: an Open Job Description template (``DIR/job.yaml``; the same file as
  ``DIR/template.yaml``, the name a Deadline Cloud job bundle uses).  Its parameters follow the
  Deadline Cloud for Blender submitter (BlenderFile, Frames, OutputDir, OutputPattern, with their
  userInterface and dataFlow) and default to the command's values; a scene outside the job folder is
  copied into ``DIR/scene/`` (OpenJD path defaults must lie inside the template's folder).  Its
  Render step has one task per chunk (OpenJD's TASK_CHUNKING extension, CONTIGUOUS chunks) and runs
  a bash script on the worker with every value as its own argument.  That runs BlenderCommand:
  ``blender`` on a farm, or ``DIR/blender_local.sh`` (``--local``: Blender's command line in the
  project's bpy, ``build.py blender``).  ``openjd run DIR/job.yaml --step Render`` renders it.
* ``flamenco``: the job type script ``DIR/restir_gi_render.js`` (farm_templates/, with the task's
  Python filled in), for the ``scripts/`` folder of a Flamenco Manager.

Both run the same Python in Blender (TASK_SETUP before the frames, TASK_CHECK after), with
``--python-exit-code 1``, so a missing extension or a failed frame fails the task.
"""
from __future__ import annotations

import argparse
import json
import os
import shlex
import shutil
import sys

from restir_gi_core.chunk_plan import parse_frames

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
FLAMENCO_SCRIPT = os.path.join(HERE, "farm_templates", "restir_gi_render.js")
FORMATS = ("OPEN_EXR_MULTILAYER", "OPEN_EXR", "PNG", "TIFF", "JPEG", "HDR", "TARGA", "WEBP")


def _q(value) -> str:
    """A YAML scalar (JSON is YAML)."""
    return json.dumps(value)


# Python that Blender runs for each task, from --python-expr.  The values come after "--" on the
# command line (sys.argv), never inside the code, so no path or setting can break or change it:
# warm-up frames, history folder ("" = none), resolution % ("" = the file's), frames to write.
# SETUP runs after the file is opened: the engine (setting it fails when the extension is not
# installed; --python-exit-code then makes Blender exit non-zero), warm-up and history folder.
TASK_SETUP = """import bpy, sys
a = sys.argv[sys.argv.index("--") + 1:]
s = bpy.context.scene
s.render.engine = "RESTIR_GI"
s.render.use_file_extension = True
s.restir_gi.warmup_frames = int(a[0])
s.restir_gi.history_dir = a[1]
if a[2]:
    s.render.resolution_percentage = int(a[2])"""
# CHECK runs after the frames: Blender's exit status stays 0 when an engine fails a frame, so the
# task fails here instead (the farm then retries it), from the engine's own record of the frames.
TASK_CHECK = """import bpy, sys
a = sys.argv[sys.argv.index("--") + 1:]
engine = [c for c in bpy.types.RenderEngine.__subclasses__() if getattr(c, "bl_idname", "") == "RESTIR_GI"]
m = sys.modules[engine[0].__module__]
if m.LAST_ERRORS:
    raise RuntimeError("ReSTIR GI: " + m.LAST_ERRORS[-1])
if len(m.FRAME_STATS) < int(a[3]):
    raise RuntimeError("ReSTIR GI rendered %d of %s frames" % (len(m.FRAME_STATS), a[3]))"""

# The task's script.  OpenJD passes every value as its own argument (no shell parsing of
# parameter values); it writes a CONTIGUOUS chunk as "A-B" (one frame: "A-A"), Blender "A..B".
RUN_SCRIPT = r"""#!/usr/bin/env bash
# One chunk: its warm-up frames (rendered inside the first frame, without output), then frames A..B.
# Arguments: Blender executable, .blend, chunk A-B, output folder, output name, format,
# resolution %, warm-up frames, history folder (empty: none).
set -euo pipefail
blender="$1" file="$2" chunk="$3" outdir="$4" pattern="$5" format="$6" percent="$7" warmup="$8" history="$9"
if [[ ! "$chunk" =~ ^([0-9]+)-([0-9]+)$ ]]; then
  echo "error: unexpected chunk '$chunk' (expected A-B; negative frames are not supported)" >&2
  exit 2
fi
first="${BASH_REMATCH[1]}"
last="${BASH_REMATCH[2]}"
setup=$(cat <<'PY'
@SETUP@
PY
)
check=$(cat <<'PY'
@CHECK@
PY
)
echo "ReSTIR GI chunk $first..$last, $warmup warm-up frames"
exec "$blender" -b "$file" --python-exit-code 1 --python-expr "$setup" \
  --render-output "$outdir/$pattern" --render-format "$format" --render-frame "$first..$last" \
  --python-expr "$check" -- "$warmup" "$history" "$percent" "$((last - first + 1))"
""".replace("@SETUP@", TASK_SETUP).replace("@CHECK@", TASK_CHECK)

# `--local`: the Blender command is this wrapper (one executable, as on a farm), which runs
# Blender's command line in the project's bpy.
LOCAL_BLENDER = """#!/usr/bin/env bash
# Blender's command line in the ReSTIR GI project's bpy (written by build.py farm-job openjd --local).
exec python3 {build} blender "$@"
"""


def openjd_template(scene: str, frames: str, chunk: int, warmup: int, job_dir: str, output: str,
                    blender: str, history_dir: str = "", fmt: str = "OPEN_EXR_MULTILAYER") -> str:
    """The job template's text.  PATH defaults are relative to the template's folder (OpenJD
    resolves them so), so the job folder may move along with the scene."""
    def rel(p):
        return os.path.relpath(os.path.abspath(p), os.path.abspath(job_dir))
    script = "\n".join("        " + line if line else "" for line in RUN_SCRIPT.splitlines())
    return f"""# Open Job Description job template: ReSTIR GI render of an animation in chunks with warm-up.
# Written by `python3 build.py farm-job openjd` (addon/devtools/farm_job.py).  Run it locally with
#   openjd run job.yaml --step Render
# or submit this folder to AWS Deadline Cloud (`deadline bundle submit`, template.yaml).  Workers need
# bash, Blender with the ReSTIR GI extension installed (BlenderCommand), and the scene and output
# folders on storage they share (or Deadline Cloud job attachments: BlenderFile is an input, OutputDir
# an output).
specificationVersion: 'jobtemplate-2023-09'
extensions:
- TASK_CHUNKING
name: {_q("ReSTIR GI: " + os.path.basename(scene) + " frames {{Param.Frames}}")}
parameterDefinitions:
- name: BlenderFile
  type: PATH
  objectType: FILE
  dataFlow: IN
  default: {_q(rel(scene))}
  userInterface:
    control: CHOOSE_INPUT_FILE
    label: Blender File
    groupLabel: Blender Settings
    fileFilters:
    - label: Blender Files
      patterns: ["*.blend"]
    - label: All Files
      patterns: ["*"]
  description: The .blend file to render.
- name: Frames
  type: STRING
  default: {_q(frames)}
  userInterface:
    control: LINE_EDIT
    label: Frames
    groupLabel: Blender Settings
  description: "The frames to render, e.g. 1-8 or 1-3,8,11-15."
- name: ChunkSize
  type: INT
  default: {chunk}
  minValue: 1
  userInterface:
    control: SPIN_BOX
    label: Frames per Task
    groupLabel: ReSTIR GI
  description: At most this many frames per task; one Blender process renders them in order, reusing each frame's history.
- name: WarmupFrames
  type: INT
  default: {warmup}
  minValue: 0
  userInterface:
    control: SPIN_BOX
    label: Warm-up Frames
    groupLabel: ReSTIR GI
  description: Frames rendered before each chunk without output, so that its first frame starts with ReSTIR history.
- name: HistoryDir
  type: PATH
  objectType: DIRECTORY
  dataFlow: INOUT
  default: {_q(history_dir)}
  userInterface:
    control: CHOOSE_DIRECTORY
    label: History Folder
    groupLabel: ReSTIR GI
  description: "Optional folder on shared storage: a chunk starts from the history of its previous frame when another task left it there, and warms up otherwise. Empty: no history files."
- name: OutputDir
  type: PATH
  objectType: DIRECTORY
  dataFlow: OUT
  default: {_q(rel(output))}
  userInterface:
    control: CHOOSE_DIRECTORY
    label: Output Directory
    groupLabel: Output
  description: Where the frames are written.
- name: OutputPattern
  type: STRING
  default: "frame_####"
  userInterface:
    control: LINE_EDIT
    label: Output File Name
    groupLabel: Output
  description: Blender's output name; '#' is a digit of the frame number.
- name: Format
  type: STRING
  default: {_q(fmt)}
  allowedValues: {json.dumps(list(FORMATS))}
  userInterface:
    control: DROPDOWN_LIST
    label: Output Format
    groupLabel: Output
- name: ResolutionPercentage
  type: INT
  default: 100
  minValue: 1
  maxValue: 10000
  userInterface:
    control: SPIN_BOX
    label: Resolution %
    groupLabel: Output
  description: The scene's resolution scale for this job (Output Properties > Format > %).
- name: BlenderCommand
  type: STRING
  default: {_q(blender)}
  userInterface:
    control: LINE_EDIT
    label: Blender Command
    groupLabel: Blender Settings
  description: "The Blender executable on the worker, with the ReSTIR GI extension installed (one path, no arguments). Without a Blender installation: the blender_local.sh that build.py farm-job openjd --local writes."
steps:
- name: Render
  parameterSpace:
    taskParameterDefinitions:
    - name: Frame
      type: CHUNK[INT]
      range: "{{{{Param.Frames}}}}"
      chunks:
        defaultTaskCount: "{{{{Param.ChunkSize}}}}"
        rangeConstraint: CONTIGUOUS
  script:
    embeddedFiles:
    - name: Render
      type: TEXT
      filename: render_chunk.sh
      runnable: true
      data: |
{script}
    actions:
      onRun:
        command: "{{{{Task.File.Render}}}}"
        args: ["{{{{Param.BlenderCommand}}}}", "{{{{Param.BlenderFile}}}}", "{{{{Task.Param.Frame}}}}", "{{{{Param.OutputDir}}}}",
               "{{{{Param.OutputPattern}}}}", "{{{{Param.Format}}}}", "{{{{Param.ResolutionPercentage}}}}",
               "{{{{Param.WarmupFrames}}}}", "{{{{Param.HistoryDir}}}}"]
"""


def openjd_frames(text: str) -> str:
    """A frame list in OpenJD's range syntax ("1-8,10"), from Blender's or Flamenco's ("1..8, 10")."""
    ranges = parse_frames(text)
    if ranges[0][0] < 0:
        raise ValueError("negative frames are not supported (Blender's command line reads -N as relative)")
    return ",".join(f"{a}-{b}" if b > a else f"{a}" for a, b in ranges)


def _inside(path: str, folder: str) -> bool:
    return os.path.commonpath([os.path.abspath(path), folder]) == folder


def write_openjd(args) -> int:
    scene = os.path.abspath(args.scene or os.path.join(ROOT, "blend_scenes", "animation.blend"))
    if not os.path.isfile(scene) or not scene.endswith(".blend"):
        raise SystemExit(f"error: not a .blend file: {scene}")
    try:
        frames = openjd_frames(args.frames)
    except ValueError as e:
        raise SystemExit(f"error: --frames: {e}")
    if args.chunk < 1 or args.warmup < 0:
        raise SystemExit("error: --chunk must be at least 1 and --warmup 0 or more")
    out = os.path.abspath(args.out)
    history = os.path.abspath(args.history_dir) if args.history_dir else ""
    if history and not _inside(history, out):
        raise SystemExit(f"error: --history-dir must lie inside the job folder {out} (OpenJD path defaults cannot "
                         "point outside it); for another folder pass it when the job runs: -p HistoryDir=PATH")
    os.makedirs(out, exist_ok=True)
    if not _inside(scene, out):
        # OpenJD's PATH defaults must lie inside the template's folder: the job folder gets a copy of
        # the scene (as a Deadline Cloud job bundle attaches it).  Files it links by relative path
        # must be packed into it (File > External Data > Pack Resources).
        copy = os.path.join(out, "scene", os.path.basename(scene))
        os.makedirs(os.path.dirname(copy), exist_ok=True)
        shutil.copyfile(scene, copy)
        scene = copy
    blender = args.blender or "blender"
    if args.local and not args.blender:
        blender = os.path.join(out, "blender_local.sh")
        with open(blender, "w") as f:
            f.write(LOCAL_BLENDER.format(build=shlex.quote(os.path.join(ROOT, "build.py"))))
        os.chmod(blender, 0o755)
    text = openjd_template(scene, frames, args.chunk, args.warmup, out, os.path.join(out, "frames"), blender,
                           os.path.relpath(history, out) if history else "", args.format)
    for name in ("job.yaml", "template.yaml"):
        with open(os.path.join(out, name), "w") as f:
            f.write(text)
    print(f"wrote {os.path.join(out, 'job.yaml')} (and template.yaml for a Deadline Cloud job bundle); "
          f"render it with: openjd run {os.path.join(out, 'job.yaml')} --step Render")
    return 0


def flamenco_script() -> str:
    """The job type script: farm_templates/restir_gi_render.js with the task's Python (TASK_SETUP,
    TASK_CHECK) filled in, so both farms run the same code."""
    with open(FLAMENCO_SCRIPT) as f:
        text = f.read()
    return text.replace("__TASK_SETUP__", json.dumps(TASK_SETUP)).replace("__TASK_CHECK__", json.dumps(TASK_CHECK))


def write_flamenco(args) -> int:
    out = os.path.abspath(args.out)
    os.makedirs(out, exist_ok=True)
    dest = os.path.join(out, os.path.basename(FLAMENCO_SCRIPT))
    with open(dest, "w") as f:
        f.write(flamenco_script())
    print(f"wrote {dest}; copy it into the scripts/ folder next to flamenco-manager, then Refresh from Manager")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="build.py farm-job", description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="kind", required=True)
    o = sub.add_parser("openjd", help="an Open Job Description template (AWS Deadline Cloud, openjd run)")
    o.add_argument("scene", nargs="?", help="the .blend (default: blend_scenes/animation.blend)")
    o.add_argument("--frames", default="1-8", help="frames, e.g. 1-8 or 1-3,8,11-15 (default 1-8)")
    o.add_argument("--chunk", type=int, default=4, help="at most this many frames per task (default 4)")
    o.add_argument("--warmup", type=int, default=2, help="warm-up frames before each chunk (default 2)")
    o.add_argument("--history-dir", help="a shared history folder inside the job folder (default: none; "
                                         "another one is given when the job runs, -p HistoryDir=PATH)")
    o.add_argument("--format", default="OPEN_EXR_MULTILAYER", choices=FORMATS)
    o.add_argument("--blender", help="the Blender command on the workers (default: blender)")
    o.add_argument("--local", action="store_true",
                   help="default the Blender command to DIR/blender_local.sh, which runs this project's "
                        "`python3 build.py blender`")
    o.add_argument("--out", required=True, help="the job folder: job.yaml, template.yaml, frames/")
    o.set_defaults(fn=write_openjd)
    fl = sub.add_parser("flamenco", help="a Flamenco job type script (restir_gi_render.js)")
    fl.add_argument("--out", required=True)
    fl.set_defaults(fn=write_flamenco)
    args = ap.parse_args(argv)
    return args.fn(args)


if __name__ == "__main__":
    sys.exit(main())
