"""``python3 build.py farm-quality``: how much a farm chunk's first frame loses against a continuous
render, for each warm-up count.

A continuous ReSTIR GI render of frames A..B has a-A frames of history at frame a.  A chunk starting
at a (restir_gi_core/chunk_plan.py) has W: its warm-up frames a-W..a-1.  For every chunk's first
frame a > A and every W, the command renders both over K seeds (each frame with its own noise
pattern, as the engine does) and measures relMSE against our path-traced reference of frame a (the
study's, cached in docs/study/cache).  The ratio is mean relMSE(chunk) / mean relMSE(continuous):
1 means the chunk boundary cannot be seen in the error.  W >= a - A warms up over the whole
continuous history (W = a - A renders exactly the continuous chain).  With a shared history folder a
chunk whose previous chunk has finished renders exactly the continuous frame (tests/test_farm.py,
tests/test_history_cache.py), so it is not measured here.

Writes DIR/farm_boundaries.json and farm_boundaries.md (default DIR: docs/).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np
from restir_gi_core.chunk_plan import plan

from .images import rel_mse
from .harness import ROOT
from .study.methods import export_frames, restir_sequence, scene_path
from .study.references import reference

BOUNCES = 4


def measure(scene: str, frames: tuple, chunk: int, warmups: list, seeds: int, w: int, h: int, reference_spp: int,
            cache: str) -> dict:
    a0, b0 = frames
    first_frames = [c.first for c in plan(frames, chunk, 0) if c.first > a0]
    lo = min(a0, min(first_frames) - max(warmups))
    scenes = {sc.frame: sc for sc in export_frames(scene_path(scene), range(lo, b0 + 1))}
    name = os.path.splitext(os.path.basename(scene_path(scene)))[0]
    refs = {a: reference(cache, name, scenes[a], w, h, BOUNCES, reference_spp) for a in first_frames}
    continuous = {a: [] for a in first_frames}
    chunked = {(a, k): [] for a in first_frames for k in warmups}
    for s in range(seeds):
        seed = 3000 + 37 * s
        seq = restir_sequence([scenes[f] for f in range(a0, b0 + 1)], w, h, seed, BOUNCES)
        for a in first_frames:
            continuous[a].append(rel_mse(seq[a - a0].passes["Combined"], refs[a][0]))
        for a in first_frames:
            for k in warmups:
                last = restir_sequence([scenes[f] for f in range(a - k, a + 1)], w, h, seed, BOUNCES)[-1]
                chunked[(a, k)].append(rel_mse(last.passes["Combined"], refs[a][0]))
    rows = []
    for a in first_frames:
        cont = float(np.mean(continuous[a]))
        for k in warmups:
            ch = float(np.mean(chunked[(a, k)]))
            rows.append({"first_frame": a, "history_frames": a - a0, "warmup": k, "relmse_chunk": ch,
                         "relmse_continuous": cont, "ratio": ch / cont if cont > 0 else float("nan"),
                         "whole_history": k >= a - a0})
    return {"scene": name, "frames": list(frames), "chunk": chunk, "warmups": warmups, "seeds": seeds,
            "resolution": f"{w}x{h}", "bounces": BOUNCES,
            "references": {str(a): {"spp": r[1], "std_error": r[2]} for a, r in refs.items()}, "rows": rows}


def table(result: dict) -> str:
    """Markdown: one row per warm-up count, one column per chunk's first frame."""
    firsts = sorted({r["first_frame"] for r in result["rows"]})
    by = {(r["first_frame"], r["warmup"]): r for r in result["rows"]}
    head = "| warm-up frames | " + " | ".join(f"chunk from frame {a} ({a - result['frames'][0]} frames of history)"
                                              for a in firsts) + " |"
    lines = [head, "|---|" + "---|" * len(firsts)]
    for k in result["warmups"]:
        cells = []
        for a in firsts:
            r = by[(a, k)]
            k_all = a - result["frames"][0]     # the continuous render's history at frame a
            cells.append(f"{r['ratio']:.3f}" + (" (the continuous chain)" if k == k_all else
                                                 " (more history)" if k > k_all else ""))
        lines.append(f"| {k} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="build.py farm-quality", description=__doc__.split("\n")[0])
    ap.add_argument("--scene", default="animation", help="a bundled scene name or a .blend (default: animation)")
    ap.add_argument("--frames", default="1-8", help="the animation's frames A-B (default 1-8)")
    ap.add_argument("--chunk", type=int, default=2, help="frames per chunk (default 2: chunks start at 3, 5, 7)")
    ap.add_argument("--warmups", default="0,1,2,4", help="warm-up counts to measure (default 0,1,2,4)")
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--resolution", default="160x90")
    ap.add_argument("--reference-spp", type=int, default=512)
    ap.add_argument("--out", default=os.path.join(ROOT, "docs"))
    a = ap.parse_args(argv)
    try:
        first, last = (int(v) for v in a.frames.split("-"))
        warmups = sorted({int(v) for v in a.warmups.split(",")})
        w, h = (int(v) for v in a.resolution.lower().split("x"))
    except ValueError:
        print("error: --frames A-B, --warmups N,N,... and --resolution WxH", file=sys.stderr)
        return 2
    if a.chunk < 1 or min(warmups) < 0 or last - first + 1 <= a.chunk:
        print("error: the frames must hold more than one chunk, and warm-ups be 0 or more", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    result = measure(a.scene, (first, last), a.chunk, warmups, a.seeds, w, h, a.reference_spp,
                     os.path.join(ROOT, "docs", "study", "cache"))
    result["command"] = ("python3 build.py farm-quality " + " ".join(argv if argv is not None else sys.argv[1:])).strip()
    result["seconds"] = time.perf_counter() - t0
    os.makedirs(a.out, exist_ok=True)
    with open(os.path.join(a.out, "farm_boundaries.json"), "w") as f:
        json.dump(result, f, indent=1)
    md = (f"# Quality at farm chunk boundaries\n\nWritten by `{result['command']}` in {result['seconds']:.0f} s.\n\n"
          f"{result['scene']}, frames {first}-{last} in chunks of {a.chunk}, {w}x{h}, ReSTIR GI with one chain, "
          f"{a.seeds} seeds. Each cell: mean relMSE of the chunk's first frame / mean relMSE of the same frame "
          f"in the continuous render (against a {a.reference_spp}-spp path-traced reference).\n\n{table(result)}\n")
    with open(os.path.join(a.out, "farm_boundaries.md"), "w") as f:
        f.write(md)
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
