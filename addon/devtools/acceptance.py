"""The acceptance measurement of the bundled features scene (issue 12's "done when"), side by side
with Cycles in one run:

    python3 build.py acceptance [--spp 1024] [--cycles-spp 4096] [--out docs/features_acceptance.md]

* our path tracer at 1024 spp against Cycles at 4096 spp (relMSE, per-channel mean ratios), with
  Cycles at 1024 spp against the same reference for scale;
* ReSTIR GI (4 chains, frames 1-8 of the camera motion, history carried) on frame 8: mean ratios;
* the export's warnings (none expected: every node of the scene is supported).
Frame 8 of features.blend at 160 x 90, the scene's bounce limit, Cycles as configure_cycles sets it.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import bpy
import numpy as np
from restir_gi_core import RenderSettings, render_frame

from ..export import export_scene
from .harness import ROOT, ensure_addon
from .images import rel_mse
from .study.methods import export_frames, restir_sequence, scene_path
from .study.references import cycles_render


def image(result) -> np.ndarray:
    return result.passes["Combined"][..., :3].astype(np.float64)


def means(img, ref):
    return img.mean(axis=(0, 1)) / ref.mean(axis=(0, 1))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="build.py acceptance")
    ap.add_argument("--scene", default="features")
    ap.add_argument("--resolution", default="160x90")
    ap.add_argument("--frame", type=int, default=8)
    ap.add_argument("--spp", type=int, default=1024, help="our path tracer's samples")
    ap.add_argument("--cycles-spp", type=int, default=4096, help="the Cycles reference's samples")
    ap.add_argument("--chains", type=int, default=4, help="ReSTIR GI chains per pixel")
    ap.add_argument("--out", default=os.path.join(ROOT, "docs", "features_acceptance.md"))
    a = ap.parse_args(argv)
    command = ("python3 build.py acceptance " + " ".join(argv if argv is not None else sys.argv[1:])).strip()
    w, h = (int(x) for x in a.resolution.lower().split("x"))
    path = scene_path(a.scene)
    ensure_addon()
    bpy.ops.wm.open_mainfile(filepath=path)
    sc = bpy.context.scene
    bounces = sc.restir_gi.max_bounces
    sc.frame_set(a.frame)
    warnings = export_scene(bpy.context.evaluated_depsgraph_get()).warnings
    frames = export_frames(path, range(1, a.frame + 1))
    print(f"Cycles {a.cycles_spp} spp (reference) ...", flush=True)
    ref, t_ref = cycles_render(path, a.frame, w, h, bounces, samples=a.cycles_spp, seed=1)
    cyc, t_cyc = cycles_render(path, a.frame, w, h, bounces, samples=a.spp, seed=2)
    print(f"path tracer {a.spp} spp ...", flush=True)
    t0 = time.perf_counter()
    pt = image(render_frame(frames[-1], RenderSettings(w, h, samples=a.spp, max_bounces=bounces, seed=3)))
    t_pt = time.perf_counter() - t0
    print(f"ReSTIR GI, {a.chains} chains, frames 1-{a.frame} ...", flush=True)
    t0 = time.perf_counter()
    seq = restir_sequence(frames, w, h, 4, bounces, samples=a.chains)
    t_restir = time.perf_counter() - t0
    restir = image(seq[-1])
    rows = [("Cycles", a.spp, t_cyc, rel_mse(cyc, ref), means(cyc, ref)),
            ("our path tracer", a.spp, t_pt, rel_mse(pt, ref), means(pt, ref)),
            (f"ReSTIR GI ({a.chains} chains, frame {a.frame} after {a.frame - 1})", a.chains, t_restir / len(seq),
             rel_mse(restir, ref), means(restir, ref))]
    crit_pt = rows[1][3] < 0.02 and np.all(np.abs(rows[1][4] - 1) < 0.02)
    crit_restir = np.all(np.abs(rows[2][4] - 1) < 0.05)
    lines = [f"# Acceptance: {a.scene}.blend against Cycles", "",
             f"Measured by `{command}` on a {os.cpu_count()}-core machine: frame {a.frame} at {w} x {h}, "
             f"{bounces} bounces, reference Cycles at {a.cycles_spp} spp ({t_ref:.0f} s).", "",
             "| renderer | spp / chains | seconds per frame | relMSE vs reference | mean ratio R, G, B |",
             "|---|---|---|---|---|"]
    for name, spp, t, r, m in rows:
        lines.append(f"| {name} | {spp} | {t:.1f} | {r:.4f} | {m[0]:.3f}, {m[1]:.3f}, {m[2]:.3f} |")
    lines += ["", f"- Path tracer within relMSE 0.02 and every channel mean within 2 %: "
                  f"{'yes' if crit_pt else 'no'}.",
              f"- ReSTIR GI frame-{a.frame} means within 5 %: {'yes' if crit_restir else 'no'}.",
              f"- Export warnings: {len(warnings)}" + (": " + "; ".join(warnings) if warnings else " (none)."), ""]
    text = "\n".join(lines)
    print(text)
    os.makedirs(os.path.dirname(a.out), exist_ok=True)
    with open(a.out, "w") as f:
        f.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
