// SPDX-License-Identifier: GPL-3.0-or-later
//
// Flamenco job type "ReSTIR GI Render": Flamenco's Simple Blender Render for the ReSTIR GI engine,
// plus warm-up frames and an optional shared history folder.
//
// ReSTIR GI reuses the previous frame, so each task (a chunk of frames, rendered by one Blender
// process) first renders `warmup_frames` frames before its chunk without writing them (the engine's
// Warm-up Frames setting), then writes its own frames.  With a history folder on shared storage, a
// chunk whose previous frame another task already rendered starts from that frame's history instead.
// Chunks never span a gap in the frame list, and each contiguous range is split into balanced chunks
// of at most `chunk_size` frames (as restir_gi_core/chunk_plan.py and Open Job Description split).
//
// Install: copy this file into the `scripts/` folder next to the flamenco-manager executable (the
// Manager reads it on every request), then press "Refresh from Manager" in Flamenco's Blender add-on.
// Workers need the ReSTIR GI extension installed in the Blender that `{blender}` runs.
// Written by `python3 build.py farm-job flamenco` (from addon/devtools/farm_templates/, with the
// task's Python filled in).

const JOB_TYPE = {
    label: "ReSTIR GI Render",
    description: "Render a sequence of frames with ReSTIR GI, each chunk warmed up with the frames before it",
    settings: [
        // Settings for artists to determine:
        { key: "frames", type: "string", required: true,
          eval: "f'{C.scene.frame_start}-{C.scene.frame_end}'",
          evalInfo: { showLinkButton: true, description: "Scene frame range" },
          description: "Frame range to render. Examples: '47', '1-30', '3, 5-10, 47-327'" },
        { key: "chunk_size", type: "int32", default: 8, propargs: { min: 1 }, visible: "submission",
          description: "Number of frames to render in one Blender render task (at most; chunks of a range are balanced)" },
        { key: "warmup_frames", type: "int32", default: 4, propargs: { min: 0, max: 1000 }, visible: "submission",
          eval: "C.scene.restir_gi.warmup_frames if C.scene.restir_gi.warmup_frames else 4",
          description: "Frames rendered without output before each chunk, so its first frame starts with ReSTIR history" },
        { key: "history_dir", type: "string", subtype: "dir_path", required: false, default: "", visible: "submission",
          description: "Optional folder on shared storage for ReSTIR history: a chunk starts from the history of its " +
                       "previous frame when another task left it there, and warms up otherwise" },

        // render_output_root + add_path_components determine the value of render_output_path.
        { key: "render_output_root", type: "string", subtype: "dir_path", required: true, visible: "submission",
          description: "Base directory of where render output is stored. Will have some job-specific parts appended to it" },
        { key: "add_path_components", type: "int32", required: true, default: 0, propargs: { min: 0, max: 32 },
          visible: "submission",
          description: "Number of path components of the current blend file to use in the render output path" },
        { key: "render_output_path", type: "string", subtype: "file_path", editable: false,
          eval: "str(Path(abspath(settings.render_output_root), last_n_dir_parts(settings.add_path_components), jobname, '{timestamp}', '######'))",
          description: "Final file path of where render output will be saved" },

        // Automatically evaluated settings:
        { key: "blendfile", type: "string", required: true, description: "Path of the Blend file to render", visible: "web" },
        { key: "format", type: "string", required: true, eval: "C.scene.render.image_settings.file_format", visible: "web" },
        { key: "scene", type: "string", required: true, eval: "C.scene.name", visible: "web",
          description: "Name of the scene to render." },
    ]
};

const videoFormats = ["FFMPEG", "AVI_RAW", "AVI_JPEG"];

function compileJob(job) {
    print("ReSTIR GI Render job submitted");
    const settings = job.settings;
    if (videoFormats.indexOf(settings.format) >= 0) {
        throw `This job type only renders images, and not "${settings.format}"`;
    }
    const warmup = Number(settings.warmup_frames || 0);
    if (!Number.isInteger(warmup) || warmup < 0) {
        throw `warmup_frames must be a whole number of 0 or more (got ${settings.warmup_frames})`;
    }
    const chunkSize = Number(settings.chunk_size);
    if (!Number.isInteger(chunkSize) || chunkSize < 1) {
        throw `chunk_size must be a whole number of at least 1 (got ${settings.chunk_size})`;
    }
    const renderOutput = renderOutputPath(job);
    settings.render_output_path = renderOutput;   // so the job shows the output actually used
    const renderDir = path.dirname(renderOutput);
    const ranges = parseFrames(settings.frames);
    if (ranges[0][0] < 0) {
        throw "negative frames are not supported (Blender's command line reads -N as relative)";
    }
    for (const chunk of chunkPlan(ranges, chunkSize)) {
        job.addTask(authorRenderTask(settings, chunk, warmup, renderDir, renderOutput));
    }
}

// The frame list ("1-30", "3, 5-10", "1..8") as sorted, merged [first, last] ranges.
function parseFrames(text) {
    const ranges = [];
    for (const part of String(text).split(",")) {
        const m = part.trim().match(/^(-?\d+)\s*(?:(?:-|\.\.)\s*(-?\d+))?$/);
        if (!m) {
            throw `frames must look like 1-30 or 3, 5-10 (got "${text}")`;
        }
        const a = parseInt(m[1], 10);
        const b = m[2] === undefined ? a : parseInt(m[2], 10);
        if (b < a) {
            throw `frames: ${b} is before ${a} in "${part.trim()}"`;
        }
        ranges.push([a, b]);
    }
    ranges.sort((x, y) => x[0] - y[0]);
    const merged = [];
    for (const [a, b] of ranges) {
        const last = merged[merged.length - 1];
        if (last && a <= last[1] + 1) {
            last[1] = Math.max(last[1], b);
        } else {
            merged.push([a, b]);
        }
    }
    return merged;
}

// Each contiguous range of n frames in ceil(n / chunkSize) balanced chunks, the longer ones first.
function chunkPlan(ranges, chunkSize) {
    const chunks = [];
    for (const [a, b] of ranges) {
        const n = b - a + 1;
        const count = Math.ceil(n / chunkSize);
        const size = Math.floor(n / count);
        const longer = n % count;
        let first = a;
        for (let k = 0; k < count; k++) {
            const last = first + size + (k < longer ? 1 : 0) - 1;
            chunks.push([first, last]);
            first = last + 1;
        }
    }
    return chunks;
}

// Python that Blender runs for each task (--python-expr), the same as the OpenJD template's
// (addon/devtools/farm_job.py fills it in).  The values come after "--" on the command line
// (sys.argv), never inside the code: warm-up frames, history folder ("" = none), resolution %
// ("" = the file's), frames to write.  SETUP sets the engine (which fails, and with
// --python-exit-code ends Blender with an error, when the extension is not installed), the warm-up
// and the history folder; CHECK fails the task when a frame failed (Blender itself exits 0 then).
const TASK_SETUP = __TASK_SETUP__;
const TASK_CHECK = __TASK_CHECK__;

function authorRenderTask(settings, chunk, warmup, renderDir, renderOutput) {
    const [first, last] = chunk;
    const frames = first === last ? `${first}` : `${first}..${last}`;
    const name = first === last ? `render-${first}` : `render-${first}-${last}`;
    const warm = warmup === 1 ? `${first - 1}` : `${first - warmup}..${first - 1}`;
    const task = author.Task(warmup > 0 ? `${name} (warm-up ${warm})` : name, "blender");
    let args = [];
    if (settings.scene) {
        args = args.concat(["--scene", settings.scene]);
    }
    args = args.concat([
        "--python-exit-code", "1",
        "--python-expr", TASK_SETUP,
        "--render-output", path.join(renderDir, path.basename(renderOutput)),
        "--render-format", settings.format,
        "--render-frame", frames,   // the written frames only: warm-up frames are rendered inside the first one
        "--python-expr", TASK_CHECK,
        "--", `${warmup}`, settings.history_dir || "", "", `${last - first + 1}`,
    ]);
    const command = author.Command("blender-render", {
        exe: "{blender}",
        exeArgs: "{blenderArgs}",
        argsBefore: [],
        blendfile: settings.blendfile,
        args: args,
    }, last - first + 1);   // step count (Flamenco >= 3.8): one "Time:" line per written frame
    task.addCommand(command);
    return task;
}

function renderOutputPath(job) {
    const p = job.settings.render_output_path;
    if (!p) {
        throw "no render_output_path setting!";
    }
    return p.replace(/{([^}]+)}/g, (match, group0) => {
        switch (group0) {
        case "timestamp":
            return formatTimestampLocal(job.created);
        default:
            return match;
        }
    });
}
