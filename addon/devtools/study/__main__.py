"""Run the study: ``python3 build.py study [SCENE ...] [--frames A-B] [--resolution WxH] [--seeds K]
[--quick] [--out DIR]`` (see the package docstring for what it measures)."""
from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np
from restir_gi_core import RenderSettings, render_frame
from restir_gi_core.effects import EffectsPlan
from tqdm import tqdm

from ..harness import ROOT
from ..images import rel_mse
from . import plots
from .denoise import oidn
from .methods import (DENOISED, DI, EXPORT_SECONDS, SCENES, TIMING_REPEATS, chains, export_frames, median_run, path_trace, pt_budgets, restir_sequence,
                      restir_variants, scene_path, timing_rounds)
from .metrics import method_row
from .references import cycles_render, reference
from .report import write_report, write_tables

DOCS_STUDY = os.path.join(ROOT, "docs", "study")


def study_scene(path, a, out, rows, frame_rows, progress):
    """Every method on one scene; appends to rows / frame_rows, returns the scene's reference facts."""
    name = os.path.splitext(os.path.basename(path))[0]
    w, h, bounces = a.width, a.height, 4
    repeats = 1 if a.quick else TIMING_REPEATS      # renders of each timed frame (methods.timing_rounds)
    frames = export_frames(path, range(a.frames[0], a.frames[1] + 1))
    last = frames[-1]
    results = {}            # (label, budget) -> list over seeds of (image, seconds, extra)
    timed = []              # ((label, budget), seed index, Rerender)

    def add(label, budget, img, seconds, extra=None, again=None):
        runs = results.setdefault((label, budget), [])
        if again is not None:
            timed.append(((label, budget), len(runs), again))
        runs.append((img, seconds, extra or {}))

    for spp in pt_budgets(a.quick):
        for k in range(a.seeds):
            r, again = path_trace(last, w, h, spp, 1000 + 17 * k + spp, bounces, again=True)
            add("Path tracing", f"{spp} spp", r.passes["Combined"][..., :3], r.stats["render_seconds"],
                {"stages": r.stats["stages"]}, again)
            progress.step(f"{name}: path tracing {spp} spp")
    per_frame = {}
    n_chains = {}
    for label, kw in restir_variants(a.quick):
        n_chains[label] = chains(kw)
        for k in range(a.seeds):
            seq, again = restir_sequence(frames, w, h, 2000 + 31 * k, bounces, again=True, **kw)
            r = seq[-1]
            img, secs = r.passes["Combined"][..., :3], r.stats["render_seconds"]
            extra = {"stages": r.stats["stages"], "effects": r.stats["effects"]}
            if label in DENOISED:     # OIDN on our Denoising Albedo / Normal; its time is added to the render's
                img, extra["denoise_seconds"] = oidn(img, r.passes["Denoising Albedo"], r.passes["Denoising Normal"])
            add(label, f"frame {last.frame}", img, secs, extra, again)
            if label == "ReSTIR GI":
                per_frame[k] = [(fr.frame, res.passes["Combined"][..., :3], res.stats["render_seconds"])
                                for fr, res in zip(frames, seq) if fr.frame in error_frames(a.frames)]
            progress.step(f"{name}: {label}")
    # The timing repeats, in rounds over every row; then the denoise time is added to the render's.
    medians = timing_rounds([(results[key][i][1], again) for key, i, again in timed], repeats - 1)
    for (key, i, _), secs in zip(timed, medians):
        img, _, extra = results[key][i]
        results[key][i] = (img, secs + extra.get("denoise_seconds", 0.0), extra)
    # Cycles at ReSTIR GI's time.
    restir_t = float(np.median([s for _, s, _ in results[("ReSTIR GI", f"frame {last.frame}")]]))
    limit = max(restir_t, 0.01)
    oidn_check = []
    # Cycles is timed as ours is: `repeats` renders at the limit for each seed, of which the study
    # keeps the one of median error once the reference is known (the same seed, so the renders
    # differ only in how many samples the machine's speed let into the limit).
    cycles_runs = [[] for _ in range(a.seeds)]   # per seed: [(noisy image, its OIDN output, denoise s, wall s)]
    for rep in range(repeats):       # in rounds over the seeds, as ours are over the rows
        for k in range(a.seeds):
            # One render gives both rows: Cycles' noisy image and its own OIDN denoiser's output of
            # the same samples.  The denoise time is that of the same filter on the same inputs
            # through the compositor (denoise.py), measured as for ours; the two images must agree.
            p, t = cycles_render(path, last.frame, w, h, bounces, time_limit=limit, seed=50 + k, denoise=True)
            dn, dn_t = oidn(p["Noisy Image"], p["Denoising Albedo"], p["Denoising Normal"])
            oidn_check.append(rel_mse(dn, p["Combined"]))
            cycles_runs[k].append((p["Noisy Image"], p["Combined"], dn_t, t))
            if rep == repeats - 1:
                progress.step(f"{name}: Cycles equal time")
    # Our reference gets more samples until its standard error is <= 1/10 of the smallest RMSE reported.
    cache = os.path.join(out, "cache")
    # Denoised images are left out: their error is mostly OIDN's blur, far below what a reference
    # could be converged to (the report gives the reference's share of their relMSE).
    ref, spp_used, se = reference(cache, name, last, w, h, bounces, a.reference_spp)

    def errors():
        return ([rel_mse(img, ref) for (label, _), v in results.items() if label not in DENOISED for img, _, _ in v]
                + [rel_mse(run[0], ref) for runs in cycles_runs for run in runs])
    errs = errors()
    while se > 0.1 * math.sqrt(min(errs)) and spp_used < a.max_reference_spp:
        need = int(spp_used * (se / (0.1 * math.sqrt(min(errs)))) ** 2 * 1.1) + 1   # SE ~ 1/sqrt(spp)
        ref, spp_used, se = reference(cache, name, last, w, h, bounces, min(max(need, spp_used * 2), a.max_reference_spp))
        errs = errors()
    progress.step(f"{name}: reference {spp_used} spp")
    for runs in cycles_runs:
        noisy, denoised, dn_t, t = median_run(runs, lambda run: rel_mse(run[0], ref))
        # Cycles' render time is its time limit (it excludes synchronisation, like our export and BVH).
        add("Cycles (equal time)", f"{limit:.3f} s limit", noisy, limit, {"wall_seconds_with_sync": t})
        add("Cycles + OIDN (equal time)", f"{limit:.3f} s limit", denoised, limit + dn_t,
            {"wall_seconds_with_sync": t, "denoise_seconds": dn_t})
    # Cycles at high spp: the check of ours.
    cyc_ref, cyc_ref_t = cycles_render(path, last.frame, w, h, bounces, samples=a.cycles_reference_spp, seed=7)
    check = rel_mse(cyc_ref, ref)
    print(f"\n{name}: relMSE(our reference, Cycles reference) = {check:.5f}  "
          f"(ours {spp_used} spp, relative std error {se:.4f}; Cycles {a.cycles_reference_spp} spp)", flush=True)
    summary = [method_row(name, label, budget, runs, ref, EXPORT_SECONDS.get(name, 0.0), n_chains.get(label, 0))
               for (label, budget), runs in results.items()]
    rows.extend(summary)
    by_frame = {sc.frame: sc for sc in frames}
    for k, seq in per_frame.items():
        for frame, img, t in seq:
            fref, _, _ = reference(cache, name, by_frame[frame], w, h, bounces, a.frame_reference_spp)
            frame_rows.append({"scene": name, "seed": k, "frame": frame, "method": "ReSTIR GI",
                               "relmse": rel_mse(img, fref), "seconds": t})
    # Path tracing on those frames at ReSTIR GI's time per frame.
    pt_spp = [(int(b.split()[0]), np.median([r[1] for r in runs])) for (l, b), runs in results.items() if l == "Path tracing"]
    per_spp = float(np.median([s / n for n, s in pt_spp]))
    for sc in frames:
        if sc.frame not in error_frames(a.frames):
            continue
        fref, _, _ = reference(cache, name, sc, w, h, bounces, a.frame_reference_spp)
        r = path_trace(sc, w, h, max(1, int(round(restir_t / max(per_spp, 1e-9)))), 77, bounces)
        frame_rows.append({"scene": name, "seed": 0, "frame": sc.frame, "method": "Path tracing (equal time)",
                           "relmse": rel_mse(r.passes["Combined"], fref), "seconds": r.stats["render_seconds"]})
    progress.step(f"{name}: per-frame errors")
    plots.crops(out, name, ref, results, last.frame)
    return {"reference_spp": spp_used, "reference_std_error": se, "cycles_reference_spp": a.cycles_reference_spp,
            "relmse_reference_vs_cycles": check, "cycles_reference_seconds": cyc_ref_t,
            "relmse_cycles_oidn_vs_compositor_oidn": float(max(oidn_check)), "reference_noise_share": se ** 2 / min(errs),
            "export_seconds": EXPORT_SECONDS.get(name, 0.0),
            "bvh_seconds": float(np.median([r["bvh_seconds"] for r in summary]))}


def error_frames(frames) -> list:
    """The frames whose error the per-frame plot shows: the 1st, 2nd, 4th, 8th, ... of the range and
    its last (each needs a reference of its own)."""
    first, last = frames
    out, k = {first, last}, 1
    while first + k - 1 < last:
        out.add(first + k - 1)
        k *= 2
    return sorted(out)


def effects_table(path, a) -> list:
    """Cost of each effect the plan leaves out: time with it forced on (alone, then all together),
    and whether the image stayed the same (it must: a stage with nothing to do adds exactly zero)."""
    name = os.path.splitext(os.path.basename(path))[0]
    sc = export_frames(path, [a.frames[0]])[0]
    s = RenderSettings(a.width, a.height, samples=4, max_bounces=4, seed=3)
    auto = render_frame(sc, s)
    rows = []
    absent = [n for n in EffectsPlan.everything().names() if n not in auto.stats["effects"]]
    for n in absent + ["(all)"]:
        kw = {"force_all_effects": True} if n == "(all)" else {"force_effects": (n,)}
        r = render_frame(sc, RenderSettings(**{**s.as_dict(), **kw}))
        rows.append({"scene": name, "effects": auto.stats["effects"], "forced": n,
                     "auto": auto.stats["render_seconds"], "forced_seconds": r.stats["render_seconds"],
                     "same": bool(np.array_equal(auto.passes["Combined"], r.passes["Combined"]))})
    return rows


class Progress:
    """Which method, which budget, time left (estimated from the work done so far)."""

    def __init__(self, total_units):
        self.bar = tqdm(total=total_units, unit="run", dynamic_ncols=True, file=sys.stdout)

    def step(self, label, units=1):
        self.bar.set_description(label[:60])
        self.bar.update(units)

    def close(self):
        self.bar.close()


def main(argv=None):
    ap = argparse.ArgumentParser(prog="build.py study")
    ap.add_argument("scenes", nargs="*", help="bundled scene names or .blend paths (default: the bundled scenes)")
    ap.add_argument("--frames", default=None, help="frame range A-B (ReSTIR GI history builds over it)")
    ap.add_argument("--resolution", default=None, help="WxH")
    ap.add_argument("--seeds", type=int, default=None)
    ap.add_argument("--quick", action="store_true", help="small images, few budgets: a minute")
    ap.add_argument("--out", default=DOCS_STUDY)
    ap.add_argument("--max-reference-spp", type=int, default=None,
                    help="cap on our reference's samples (default 64 x 1024); the report gives its standard error")
    ap.add_argument("--report-only", action="store_true", help="rewrite the markdown report from DIR's outputs")
    a = ap.parse_args(argv)
    doc = (os.path.join(ROOT, "docs", "accuracy_vs_time.md") if os.path.abspath(a.out) == DOCS_STUDY
           else os.path.join(a.out, "accuracy_vs_time.md"))
    if a.report_only:
        write_report(a.out, doc)
        return 0
    a.width, a.height = (int(v) for v in (a.resolution or ("48x27" if a.quick else "160x90")).lower().split("x"))
    f = a.frames or ("1-4" if a.quick else "1-8")
    a.frames = tuple(int(v) for v in f.split("-")) if "-" in f else (int(f), int(f))
    a.seeds = a.seeds or 3
    a.reference_spp = 256 if a.quick else 1024
    a.frame_reference_spp = 64 if a.quick else 128
    a.max_reference_spp = a.max_reference_spp or 64 * a.reference_spp
    a.cycles_reference_spp = 1024
    paths = [scene_path(s) for s in a.scenes] or [scene_path(n) for n in (["cornell_box", "animation"] if a.quick else SCENES)]
    for p in paths:
        if not os.path.isfile(p):
            print(f"error: scene file not found: {p}", file=sys.stderr)
            return 2
    names = [os.path.splitext(os.path.basename(p))[0] for p in paths]
    os.makedirs(a.out, exist_ok=True)
    per_scene = len(pt_budgets(a.quick)) * a.seeds + len(restir_variants(a.quick)) * a.seeds + a.seeds + 2
    progress = Progress(per_scene * len(names))
    rows, frame_rows, meta = [], [], {"references": {}, "stages": {}, "effects": [],
                                      "settings": {"resolution": f"{a.width}x{a.height}", "frames": list(a.frames),
                                                   "seeds": a.seeds, "bounces": 4,
                                                   "variants": dict(restir_variants(a.quick)),
                                                   "default_direct_samples": RenderSettings().restir_direct_samples,
                                                   "timing_repeats": 1 if a.quick else TIMING_REPEATS}}
    t0 = time.perf_counter()
    for path, name in zip(paths, names):
        meta["references"][name] = study_scene(path, a, a.out, rows, frame_rows, progress)
        meta["effects"].extend(effects_table(path, a))
    progress.close()
    # Stage breakdown from one ReSTIR GI and one path-traced frame of the last scene.
    sc_frames = export_frames(paths[-1], range(a.frames[0], a.frames[1] + 1))
    build = ("flatten", "bvh_build")
    for label, kw in (("ReSTIR GI", {}), ("ReSTIR DI + GI", DI)):
        seq = restir_sequence(sc_frames, a.width, a.height, 5, 4, **kw)
        meta["stages"][label] = {k: v for k, v in seq[-1].stats["stages"].items() if k not in build}
    pt = path_trace(sc_frames[-1], a.width, a.height, 4, 5, 4)
    meta["stages"]["Path tracing 4 spp"] = {k: v for k, v in pt.stats["stages"].items() if k not in build}
    meta["seconds"] = time.perf_counter() - t0
    plots.error_vs_time(a.out, rows)
    plots.error_per_frame(a.out, rows, frame_rows)
    plots.stage_times(a.out, meta["stages"])
    command = ("python3 build.py study " + " ".join(argv if argv is not None else sys.argv[1:])).strip()
    write_tables(a.out, rows, frame_rows, meta, command)
    write_report(a.out, doc)
    print(f"study written to {a.out} ({doc}) in {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
