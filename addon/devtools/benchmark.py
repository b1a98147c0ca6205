"""``python3 build.py benchmark``: ReSTIR GI frame time per stage, and an equal-time comparison
with the path tracer, on the bundled indirect-lit animation (blend_scenes/animation.blend).

* speed:      640x360, 1 chain, the default reuse (temporal + 2 spatial passes of 5 neighbours, unbiased); frames 1..F;
              median frame time and median seconds per stage over frames 2..F (frame 1 has no history).
* equal-time: at a smaller resolution, ReSTIR GI renders frames 1..F; on frame F its render time T
              and relMSE against a high-spp path-traced reference of frame F are compared with the
              path tracer's at the smallest number of samples whose measured time is at least
              that, for several seeds.
* per-sample: ``--per-sample``, on every bundled scene with a Cycles reference (tests/references, at
              its size, frame and bounces): our path tracer and Cycles at the same spp, both against
              that 16384-spp Cycles reference (relMSE over seeds: the per-sample error); then samples
              per second of both at 160x90, side by side (medians of SPEED_ROUNDS interleaved rounds).
              Cycles' time per sample is the difference of two renders (4N and N spp) over 3N, which
              cancels its fixed synchronisation cost.
* scale:      ``--large-scene N``: only per-frame overhead and memory on an N-triangle scene
              (addon/devtools/scale.py).
* profile:    ``--profile MD``: cProfile of one frame of the path tracer, ReSTIR GI and ReSTIR DI + GI at
              160x90 and 640x360, on one thread: stage seconds and the functions with the most own time.
Render time is stats["render_seconds"] (export, flatten and BVH build apart), as everywhere.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

import numpy as np
from restir_gi_core import RenderSettings, render_frame

from . import scale
from .harness import ROOT
from .images import read_exr, rel_mse
from .study.methods import export_frames, scene_path
from .study.references import cycles_render


def speed(scenes, width, height, repeats, direct_samples=4, restir_di=False):
    # The defaults (temporal + 2 spatial passes of 5 neighbours, unbiased) with 1 chain.
    s = RenderSettings(width, height, samples=1, max_bounces=4, integrator="restir",
                       restir_direct_samples=direct_samples, restir_di=restir_di)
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


SPEED_ROUNDS = 5     # per_sample: timed renders of ours and pairs of Cycles' per scene


def per_sample(spp, seeds, speed_spp=4):
    """Per-sample error and samples per second, ours (path tracer, light tree on) against Cycles."""
    ref_dir = os.path.join(ROOT, "tests", "references")
    out = {"spp": spp, "seeds": seeds, "scenes": {}}
    for name in sorted(f[:-5] for f in os.listdir(ref_dir) if f.endswith(".json")):
        with open(os.path.join(ref_dir, name + ".json")) as f:
            meta = json.load(f)
        ref = read_exr(os.path.join(ref_dir, name + ".exr"))["RGBA"][..., :3].astype(np.float64)
        w, h, frame, bounces = meta["width"], meta["height"], meta["frame"], meta["max_bounces"]
        path = scene_path(name)
        sc = export_frames(path, [frame])[0]
        ours, cyc = [], []
        for k in range(seeds):
            r = render_frame(sc, RenderSettings(w, h, samples=spp, max_bounces=bounces, seed=300 + k))
            ours.append(rel_mse(r.passes["Combined"][..., :3], ref))
            img, _ = cycles_render(path, frame, w, h, bounces, samples=spp, seed=400 + k)
            cyc.append(rel_mse(img, ref))
        # Samples per second at 160x90 (the same frame): after one untimed render of ours (its first
        # render of the scene), SPEED_ROUNDS rounds of one render of ours and one pair of Cycles',
        # interleaved so that a slow spell of the machine reaches both; the medians.
        sc = export_frames(path, [frame])[0]
        st = RenderSettings(160, 90, samples=speed_spp, max_bounces=bounces, seed=0)
        render_frame(sc, st)
        t_ours, t_c = [], []
        for k in range(SPEED_ROUNDS):
            t_ours.append(render_frame(sc, st).stats["render_seconds"])
            _, a = cycles_render(path, frame, 160, 90, bounces, samples=speed_spp, seed=k)
            _, b = cycles_render(path, frame, 160, 90, bounces, samples=4 * speed_spp, seed=k)
            t_c.append(max(b - a, 1e-6) / (3 * speed_spp))
        t_ours = statistics.median(t_ours)
        row = {"size": f"{w}x{h}", "frame": frame, "max_bounces": bounces,
               "ours_relmse": statistics.median(ours), "cycles_relmse": statistics.median(cyc),
               "ours_samples_per_second_160x90": 160 * 90 * speed_spp / t_ours,
               "cycles_samples_per_second_160x90": 160 * 90 / statistics.median(t_c)}
        row["error_ratio"] = row["ours_relmse"] / row["cycles_relmse"]
        row["speed_ratio"] = row["ours_samples_per_second_160x90"] / row["cycles_samples_per_second_160x90"]
        out["scenes"][name] = row
        print(f"  {name}: {spp} spp relMSE ours {row['ours_relmse']:.5f}, Cycles {row['cycles_relmse']:.5f} "
              f"(ours / Cycles {row['error_ratio']:.2f}); samples/s at 160x90 ours "
              f"{row['ours_samples_per_second_160x90']:.0f}, Cycles {row['cycles_samples_per_second_160x90']:.0f} "
              f"(ours / Cycles {row['speed_ratio']:.2f})", flush=True)
    return out


def profile(scene_path_, frames_n, sizes=((160, 90), (640, 360)), top=25):
    """cProfile of one frame (the last of frames_n, after the history of the others) on one thread,
    for the path tracer (4 spp) and ReSTIR GI with and without DI, at each size: the stage seconds
    and the functions that take the most time of their own.  One thread, so that time is charged to
    the numpy and Embree calls that spend it (with two, the chunk workers hide it)."""
    import cProfile
    import pstats
    frames = export_frames(scene_path_, range(1, frames_n + 1))
    variants = (("path tracer, 4 spp", dict(integrator="pt", samples=4)),
                ("ReSTIR GI", dict(integrator="restir")),
                ("ReSTIR DI + GI", dict(integrator="restir", restir_di=True, restir_direct_samples=1)))
    out = []
    for w, h in sizes:
        for label, kw in variants:
            st = RenderSettings(w, h, max_bounces=4, threads=1, **{"samples": 1, **kw})
            hist, pr = None, cProfile.Profile()
            for i, sc in enumerate(frames):
                if i == len(frames) - 1:
                    pr.enable()
                r = render_frame(sc, st, history=hist)
                hist = r.history
            pr.disable()
            rows = []
            for (file, line, fn), (cc, nc, tt, ct, _callers) in pstats.Stats(pr).stats.items():
                rows.append({"function": fn, "where": f"{os.path.relpath(file, ROOT) if file.startswith(ROOT) else os.path.basename(file)}:{line}",
                             "calls": nc, "own_seconds": tt, "cumulative_seconds": ct})
            rows.sort(key=lambda r: -r["own_seconds"])
            out.append({"size": f"{w}x{h}", "method": label, "render_seconds": r.stats["render_seconds"],
                        "stage_seconds": r.stats.get("stages", {}), "top": rows[:top]})
            print(f"  {w}x{h} {label}: {r.stats['render_seconds']:.3f} s; most own time: "
                  + ", ".join(f"{x['function']} {x['own_seconds']:.3f}" for x in rows[:5]), flush=True)
    return out


def profile_markdown(prof: list, command: str) -> str:
    lines = ["# Where a frame's time goes", "",
             f"Produced by `{command}`: cProfile of the last frame (after the history of the others), on one",
             "thread, so that the time is charged to the numpy and Embree calls that spend it. *Own* is a",
             "function's time without its callees; numpy's ufuncs appear as `reduce`, `take` and the like.", ""]
    for p in prof:
        lines += [f"## {p['method']}, {p['size']}: {p['render_seconds']:.3f} s", "",
                  "Stages: " + ", ".join(f"{k} {v:.3f} s" for k, v in sorted(p["stage_seconds"].items(), key=lambda kv: -kv[1])), "",
                  "| function | where | calls | own s | with callees s |", "|---|---|---|---|---|"]
        lines += [f"| {r['function']} | {r['where']} | {r['calls']} | {r['own_seconds']:.3f} | {r['cumulative_seconds']:.3f} |"
                  for r in p["top"]]
        lines.append("")
    return "\n".join(lines)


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
    ap.add_argument("--per-sample", action="store_true",
                    help="per-sample error and samples per second against Cycles on every bundled scene")
    ap.add_argument("--per-sample-spp", type=int, default=16)
    ap.add_argument("--profile", metavar="MD",
                    help="also profile one frame per integrator at 160x90 and 640x360 (one thread) into this markdown file")
    ap.add_argument("--large-scene", type=int, metavar="TRIANGLES",
                    help="only the scale benchmark: per-frame export, flatten and BVH seconds and peak memory on a "
                         "grid of this many triangles with a moving sphere (addon/devtools/scale.py)")
    ap.add_argument("--large-frames", type=int, default=4)
    ap.add_argument("--compare-huge-pages", action="store_true",
                    help="with --large-scene: also run each repeat with numpy's huge-page advice on (side by side)")
    ap.add_argument("--out", default=os.path.join(ROOT, "out", "benchmark.json"))
    a = ap.parse_args(argv)
    command = ("python3 build.py benchmark " + " ".join(argv if argv is not None else sys.argv[1:])).strip()
    report = {"command": command, "machine_cores": os.cpu_count()}
    if a.large_scene:
        report["large_scene"] = scale.run(a.large_scene, a.large_frames, a.repeats, compare_huge_pages=a.compare_huge_pages)
        ls = report["large_scene"]
        print(f"{ls['triangles']} triangles, {ls['repeats']} runs: frame 1 overhead {ls['frame_1_overhead_seconds']:.2f} s "
              f"(median), later frames {ls['median_later_overhead_seconds']:.2f} s (median; worst "
              f"{ls['worst_later_overhead_seconds']:.2f} s), peak RSS {ls['peak_rss_gb']:.2f} GB in the first run "
              f"({ls['peak_rss_gb_all_runs']:.2f} GB over all runs) "
              f"({ls['rss_before_first_frame_gb']:.2f} GB before the first frame)")
        if "numpy_huge_pages" in ls:
            hp = ls["numpy_huge_pages"]
            print(f"with numpy's huge-page advice: frame 1 overhead {hp['frame_1_overhead_seconds']:.2f} s, later "
                  f"frames {hp['median_later_overhead_seconds']:.2f} s (worst {hp['worst_later_overhead_seconds']:.2f} s), "
                  f"kernel THP {ls['transparent_hugepage']}")
        os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
        with open(a.out, "w") as f:
            json.dump(report, f, indent=1)
        print("written", a.out)
        return 0
    if not a.skip_speed:
        frames = export_frames(a.scene, range(1, a.frames + 1))
        # The default settings, then with one direct-light path (the frame the target describes:
        # one camera path, NEE, the GI bounce, reuse and shading).
        for key, direct in (("speed", a.direct_samples), ("speed_direct_1", 1)):
            print(f"speed (640x360, 1 chain, temporal + 2 spatial passes of 5 neighbours, unbiased, "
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
    if a.per_sample:
        print(f"per sample ({a.per_sample_spp} spp against the Cycles references; samples/s at 160x90):", flush=True)
        report["per_sample"] = per_sample(a.per_sample_spp, a.seeds)
    if a.profile:
        print("profile (one thread, the last frame):", flush=True)
        report["profile"] = profile(a.scene, a.frames)
        with open(a.profile, "w") as f:
            f.write(profile_markdown(report["profile"], command) + "\n")
        print("written", a.profile)
    os.makedirs(os.path.dirname(a.out), exist_ok=True)
    with open(a.out, "w") as f:
        json.dump(report, f, indent=1)
    print("written", a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
