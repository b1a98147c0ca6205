"""``python3 build.py benchmark``: ReSTIR GI frame time per stage, and an equal-time comparison
with the path tracer, on the bundled indirect-lit animation (blend_scenes/animation.blend).

* speed:      640x360, 1 chain, temporal + 1 spatial pass of 5 neighbours, unbiased; frames 1..F;
              median frame time and median seconds per stage over frames 2..F (frame 1 has no history).
* equal-time: at a smaller resolution, ReSTIR GI renders frames 1..F; on frame F its render time T
              and relMSE against a high-spp path-traced reference of frame F are compared with the
              path tracer's at the smallest number of samples whose measured time is at least
              that, for several seeds.
Render time is stats["render_seconds"] (export, flatten and BVH build apart), as everywhere.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

from restir_gi_core import RenderSettings, render_frame

from .harness import ROOT
from .images import rel_mse
from .study.methods import export_frames


def speed(scenes, width, height, repeats, direct_samples=4, restir_di=False):
    s = RenderSettings(width, height, samples=1, max_bounces=4, integrator="restir", restir_spatial_passes=1,
                       restir_neighbours=5, restir_unbiased=True, restir_direct_samples=direct_samples,
                       restir_di=restir_di)
    frame_times, stages, replays = [], {}, {"replays": [], "replays_skipped": []}
    for rep in range(repeats):
        hist = None
        for i, sc in enumerate(scenes):
            r = render_frame(sc, s, history=hist)
            hist = r.history
            if i == 0:
                continue
            frame_times.append(r.stats["render_seconds"])
            for k, v in r.stats["stages"].items():
                stages.setdefault(k, []).append(v)
            for k in replays:
                replays[k].append(r.stats.get(k, 0))
            print(f"  repeat {rep + 1} frame {sc.frame}: {frame_times[-1]:.3f} s, {r.stats['rays']} rays", flush=True)
    return {"resolution": f"{width}x{height}", "frames": len(scenes), "repeats": repeats,
            "median_frame_seconds": statistics.median(frame_times),
            "median_stage_seconds": {k: statistics.median(v) for k, v in stages.items()},
            # temporal suffix replays per frame, and those shown unnecessary (path_record.py)
            "median_replays": statistics.median(replays["replays"]),
            "median_replays_skipped": statistics.median(replays["replays_skipped"]),
            "settings": s.as_dict()}


def equal_time(scenes, width, height, seeds, ref_spp, direct_samples=4, restir_di=False):
    last = scenes[-1]
    t0 = time.perf_counter()
    ref = render_frame(last, RenderSettings(width, height, samples=ref_spp, max_bounces=4, seed=12345)).passes["Combined"]
    print(f"  reference: {ref_spp} spp in {time.perf_counter() - t0:.1f} s", flush=True)
    # Path tracer cost per sample on this frame (median of a short run).
    probe = render_frame(last, RenderSettings(width, height, samples=4, max_bounces=4, seed=1))
    per_spp = probe.stats["render_seconds"] / 4
    rows = []
    for seed in range(seeds):
        s = RenderSettings(width, height, samples=1, max_bounces=4, integrator="restir", seed=100 + seed,
                           restir_direct_samples=direct_samples, restir_di=restir_di)
        hist = None
        for sc in scenes:
            r = render_frame(sc, s, history=hist)
            hist = r.history
        t_restir = r.stats["render_seconds"]
        e_restir = rel_mse(r.passes["Combined"], ref)
        # The path tracer gets the smallest spp whose measured time is at least ReSTIR GI's (a timing
        # estimate alone is noisy here), so the comparison never favours ReSTIR GI.
        spp = max(1, int(t_restir / per_spp))
        while True:
            p = render_frame(last, RenderSettings(width, height, samples=spp, max_bounces=4, seed=200 + seed))
            t_pt = p.stats["render_seconds"]
            if t_pt >= t_restir or spp >= 64:
                break
            spp += 1
        e_pt = rel_mse(p.passes["Combined"], ref)
        rows.append({"seed": seed, "restir_seconds": t_restir, "restir_relmse": e_restir, "pt_spp": spp,
                     "pt_seconds": t_pt, "pt_relmse": e_pt})
        print(f"  seed {seed}: ReSTIR GI {t_restir:.2f} s relMSE {e_restir:.4f} | PT {spp} spp {t_pt:.2f} s "
              f"relMSE {e_pt:.4f}", flush=True)
    return {"resolution": f"{width}x{height}", "frame": last.frame, "history_frames": len(scenes) - 1,
            "restir_direct_samples": direct_samples, "restir_di": restir_di,
            "reference_spp": ref_spp, "runs": rows,
            "median_restir_relmse": statistics.median(r["restir_relmse"] for r in rows),
            "median_pt_relmse": statistics.median(r["pt_relmse"] for r in rows)}


def main(argv=None):
    ap = argparse.ArgumentParser(prog="build.py benchmark")
    ap.add_argument("--scene", default=os.path.join(ROOT, "blend_scenes", "animation.blend"))
    ap.add_argument("--frames", type=int, default=6, help="frames rendered (the first builds history)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--equal-time-resolution", default="160x90")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--reference-spp", type=int, default=1024)
    ap.add_argument("--direct-samples", type=int, default=4, help="ReSTIR GI direct-light paths per chain")
    ap.add_argument("--restir-di", action="store_true", help="ReSTIR DI on (restir_di.py)")
    ap.add_argument("--skip-speed", action="store_true")
    ap.add_argument("--skip-equal-time", action="store_true")
    ap.add_argument("--out", default=os.path.join(ROOT, "out", "benchmark.json"))
    a = ap.parse_args(argv)
    command = ("python3 build.py benchmark " + " ".join(argv if argv is not None else sys.argv[1:])).strip()
    report = {"command": command, "machine_cores": os.cpu_count()}
    if not a.skip_speed:
        frames = export_frames(a.scene, range(1, a.frames + 1))
        # The default settings, then with one direct-light path (the frame the target describes:
        # one camera path, NEE, the GI bounce, reuse and shading).
        for key, direct in (("speed", a.direct_samples), ("speed_direct_1", 1)):
            print(f"speed (640x360, 1 chain, temporal + 1 spatial pass of 5 neighbours, unbiased, "
                  f"{direct} direct-light paths):", flush=True)
            report[key] = speed(frames, 640, 360, a.repeats, direct, a.restir_di)
            sp = report[key]
            print(f"median frame time {sp['median_frame_seconds']:.3f} s; temporal replays per frame "
                  f"{sp['median_replays']:.0f}, skipped as unchanged {sp['median_replays_skipped']:.0f}; "
                  f"median seconds per stage:")
            for k, v in sorted(sp["median_stage_seconds"].items(), key=lambda kv: -kv[1]):
                print(f"  {k:16s} {v:.3f}")
    if not a.skip_equal_time:
        w, h = (int(x) for x in a.equal_time_resolution.lower().split("x"))
        print(f"equal time ({w}x{h}, frame {a.frames + 2} after {a.frames + 1} frames of history):", flush=True)
        report["equal_time"] = equal_time(export_frames(a.scene, range(1, a.frames + 3)), w, h, a.seeds, a.reference_spp,
                                         a.direct_samples, a.restir_di)
        et = report["equal_time"]
        print(f"median relMSE: ReSTIR GI {et['median_restir_relmse']:.4f}, path tracing {et['median_pt_relmse']:.4f}")
    os.makedirs(os.path.dirname(a.out), exist_ok=True)
    with open(a.out, "w") as f:
        json.dump(report, f, indent=1)
    print("written", a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
