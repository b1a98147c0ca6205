"""``python3 build.py farm-job openjd|flamenco``: render-farm jobs that keep ReSTIR's temporal reuse.

Both split the frames as ``restir_gi_core.chunk_plan`` does -- balanced chunks of at most N frames,
never across a gap -- and give every task W warm-up frames (the engine's *Warm-up Frames*: rendered
before the chunk, without output) and an optional shared history folder.

* ``openjd``: an Open Job Description template (``DIR/job.yaml``; the same file as
  ``DIR/template.yaml``, the name a Deadline Cloud job bundle uses).  Its parameters follow the
  Deadline Cloud for Blender submitter (BlenderFile, Frames, OutputDir, OutputPattern, with their
  userInterface and dataFlow) and default to the command's values; a scene outside the job folder is
  copied into ``DIR/scene/`` (OpenJD path defaults must lie inside the template's folder).  Its Render step has one task per
  chunk (OpenJD's TASK_CHUNKING extension, CONTIGUOUS chunks) and runs a bash script on the worker,
  which runs BlenderCommand: ``blender`` on a farm, or ``python3 build.py blender`` (Blender's
  command line in the project's bpy) locally.  ``openjd run DIR/job.yaml --step Render`` renders it.
* ``flamenco``: the job type script ``DIR/restir_gi_render.js`` (farm_templates/), for the
  ``scripts/`` folder of a Flamenco Manager.
"""
from __future__ import annotations

import argparse
import json
import os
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


# The task's script.  OpenJD writes a CONTIGUOUS chunk as "A-B" (one frame: "A-A"); Blender's
# notation is "A..B".  BlenderCommand is left unquoted so that it may be several words.
RUN_SCRIPT = r"""#!/usr/bin/env bash
set -euo pipefail
chunk='{{Task.Param.Frame}}'
if [[ ! "$chunk" =~ ^(-?[0-9]+)-(-?[0-9]+)$ ]]; then
  echo "error: unexpected chunk '$chunk' (expected A-B)" >&2
  exit 2
fi
first="${BASH_REMATCH[1]}"
last="${BASH_REMATCH[2]}"
settings="import bpy; s = bpy.context.scene; s.render.engine = 'RESTIR_GI'; s.render.use_file_extension = True"
settings="$settings; s.render.resolution_percentage = {{Param.ResolutionPercentage}}"
settings="$settings; s.restir_gi.warmup_frames = {{Param.WarmupFrames}}; s.restir_gi.history_dir = r'{{Param.HistoryDir}}'"
echo "ReSTIR GI chunk $first..$last, warm-up frames {{Param.WarmupFrames}}"
{{Param.BlenderCommand}} -b '{{Param.BlenderFile}}' --python-expr "$settings" \
  --render-output '{{Param.OutputDir}}/{{Param.OutputPattern}}' --render-format '{{Param.Format}}' \
  --render-frame "$first..$last"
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
  type: STRING
  default: {_q(history_dir)}
  userInterface:
    control: LINE_EDIT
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
  description: "The Blender executable on the worker (with the ReSTIR GI extension installed), or, without a Blender installation, python3 /path/to/build.py blender."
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
"""


def write_openjd(args) -> int:
    scene = os.path.abspath(args.scene or os.path.join(ROOT, "blend_scenes", "animation.blend"))
    if not os.path.isfile(scene) or not scene.endswith(".blend"):
        raise SystemExit(f"error: not a .blend file: {scene}")
    try:
        parse_frames(args.frames)
    except ValueError as e:
        raise SystemExit(f"error: --frames: {e}")
    if args.chunk < 1 or args.warmup < 0:
        raise SystemExit("error: --chunk must be at least 1 and --warmup 0 or more")
    out = os.path.abspath(args.out)
    os.makedirs(out, exist_ok=True)
    if os.path.commonpath([scene, out]) != out:
        # OpenJD's PATH defaults must lie inside the template's folder: the job folder gets a copy of
        # the scene (as a Deadline Cloud job bundle attaches it).  Files it links by relative path
        # must be packed into it (File > External Data > Pack Resources).
        copy = os.path.join(out, "scene", os.path.basename(scene))
        os.makedirs(os.path.dirname(copy), exist_ok=True)
        shutil.copyfile(scene, copy)
        scene = copy
    blender = args.blender or (f"python3 {os.path.join(ROOT, 'build.py')} blender" if args.local else "blender")
    text = openjd_template(scene, args.frames, args.chunk, args.warmup, out, os.path.join(out, "frames"), blender,
                           os.path.abspath(args.history_dir) if args.history_dir else "", args.format)
    for name in ("job.yaml", "template.yaml"):
        with open(os.path.join(out, name), "w") as f:
            f.write(text)
    print(f"wrote {os.path.join(out, 'job.yaml')} (and template.yaml for a Deadline Cloud job bundle); "
          f"render it with: openjd run {os.path.join(out, 'job.yaml')} --step Render")
    return 0


def write_flamenco(args) -> int:
    out = os.path.abspath(args.out)
    os.makedirs(out, exist_ok=True)
    dest = os.path.join(out, os.path.basename(FLAMENCO_SCRIPT))
    shutil.copyfile(FLAMENCO_SCRIPT, dest)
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
    o.add_argument("--history-dir", help="a shared history folder (default: none)")
    o.add_argument("--format", default="OPEN_EXR_MULTILAYER", choices=FORMATS)
    o.add_argument("--blender", help="the Blender command on the workers (default: blender)")
    o.add_argument("--local", action="store_true",
                   help="default the Blender command to this project's `python3 build.py blender`")
    o.add_argument("--out", required=True, help="the job folder: job.yaml, template.yaml, frames/")
    o.set_defaults(fn=write_openjd)
    fl = sub.add_parser("flamenco", help="a Flamenco job type script (restir_gi_render.js)")
    fl.add_argument("--out", required=True)
    fl.set_defaults(fn=write_flamenco)
    args = ap.parse_args(argv)
    return args.fn(args)


if __name__ == "__main__":
    sys.exit(main())
