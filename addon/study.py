"""``python3 build.py study``: what accuracy costs in time, measured the same way for every method.

For each scene (default: the bundled ones) it
1. makes references: our path tracer at high spp (cached as EXR + per-pixel variance EXR, spp and seed
   recorded, more spp until its standard error is <= 1/10 of the smallest RMSE reported) and Cycles at
   high spp (denoising, adaptive sampling, clamps, Filter Glossy off, box filter, same bounces); the
   relMSE between the two references is printed: it is the correctness check;
2. renders each method at several budgets over K independent seeds: path tracing (spp sweep); ReSTIR GI
   initial-only, temporal-only, spatial-only, spatio-temporal, biased; sweeps of M cap, neighbours,
   spatial passes and chains; Cycles at equal time (its time_limit);
3. measures relMSE (mean((v - r)^2) / mean(r^2)), the per-pixel variant mean((v - r)^2 / (r^2 + 0.01)),
   mean FLIP, bias^2 and variance over the seeds, efficiency 1 / (relMSE * seconds); for animations the
   error of every frame.  Time = render time from the renderer's stats (export and BVH build apart);
4. writes plots, tables (markdown + CSV), crops, FLIP maps and all raw numbers into DIR.

``--quick`` is the small version the test suite runs (a few minutes on 2 cores).
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import os
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENES = ("cornell_box", "sun_room", "animation")


# -- helpers -------------------------------------------------------------------------------------
def rel_mse(img, ref):
    img, ref = np.asarray(img, np.float64)[..., :3], np.asarray(ref, np.float64)[..., :3]
    return float(np.mean((img - ref) ** 2) / np.mean(ref ** 2))


def rel_mse_per_pixel(img, ref):
    img, ref = np.asarray(img, np.float64)[..., :3], np.asarray(ref, np.float64)[..., :3]
    return float(np.mean((img - ref) ** 2 / (ref ** 2 + 0.01)))


def flip_mean(img, ref):
    import flip_evaluator as flip
    err, mean, _ = flip.evaluate(np.ascontiguousarray(ref[..., :3], np.float32),
                                 np.ascontiguousarray(img[..., :3], np.float32), "HDR")
    return float(mean), err


def write_exr(path, arr):
    import OpenEXR
    arr = np.ascontiguousarray(arr, np.float32)
    chans = {"RGB": arr[..., :3]} if arr.ndim == 3 and arr.shape[-1] >= 3 else {"Y": arr.reshape(arr.shape[:2])}
    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}, chans).write(path)


def read_exr_rgb(path):
    import OpenEXR
    with OpenEXR.File(path) as f:
        ch = f.channels()
        return np.asarray(ch["RGB"].pixels if "RGB" in ch else ch["Y"].pixels, np.float64)


def render_seconds(stats):
    return stats["seconds"] - stats["stages"].get("bvh_build", 0.0) - stats["stages"].get("flatten", 0.0)


class Progress:
    """Which method, which budget, time left (estimated from the work done so far)."""

    def __init__(self, total_units):
        from tqdm import tqdm
        self.bar = tqdm(total=total_units, unit="run", dynamic_ncols=True, file=sys.stdout)

    def step(self, label, units=1):
        self.bar.set_description(label[:60])
        self.bar.update(units)

    def close(self):
        self.bar.close()


# -- scenes and renders -----------------------------------------------------------------------------
EXPORT_SECONDS = {}   # scene file -> median export seconds per frame (reported apart from render time)


def export_frames(path, frames):
    import bpy
    import addon
    from addon.export import export_scene
    if not hasattr(bpy.types.Scene, "restir_gi"):
        addon.register()
    bpy.ops.wm.open_mainfile(filepath=path)
    sc = bpy.context.scene
    out, secs = [], []
    for f in frames:
        sc.frame_set(f)
        t0 = time.perf_counter()
        cs = export_scene(bpy.context.evaluated_depsgraph_get())
        secs.append(time.perf_counter() - t0)
        cs.frame = f
        out.append(cs)
    EXPORT_SECONDS[os.path.splitext(os.path.basename(path))[0]] = float(np.median(secs))
    return out


def path_trace(scene, w, h, spp, seed, bounces):
    from restir_gi_core import RenderSettings, render_frame
    r = render_frame(scene, RenderSettings(w, h, samples=spp, max_bounces=bounces, seed=seed))
    return r


def restir_sequence(frames, w, h, seed, bounces, **kw):
    """ReSTIR GI over consecutive frames (history carried); returns the FrameResults."""
    from restir_gi_core import RenderSettings, render_frame
    s = RenderSettings(w, h, samples=kw.pop("samples", 1), max_bounces=bounces, integrator="restir", seed=seed, **kw)
    out, hist = [], None
    for sc in frames:
        r = render_frame(sc, s, history=hist)
        hist = r.history
        out.append(r)
    if hist is not None:
        hist.close()
    return out


def reference(cache_dir, name, scene, w, h, bounces, min_spp):
    """Our high-spp path-traced reference, cached with its per-pixel variance; returns (image, spp,
    relative RMS standard error).  Asking for more spp than the cache holds renders only the extra
    samples (another seed) and merges them, so raising the gate never repeats work."""
    from restir_gi_core import RenderSettings, render_frame
    os.makedirs(cache_dir, exist_ok=True)
    tag = f"{name}_{w}x{h}_b{bounces}_f{scene.frame}"
    meta_p = os.path.join(cache_dir, tag + ".json")
    spp, mean, m2 = 0, None, None          # running mean image and sum of squared luminance deviations
    if os.path.exists(meta_p):
        with open(meta_p) as f:
            meta = json.load(f)
        spp = meta["spp"]
        mean = read_exr_rgb(os.path.join(cache_dir, tag + ".exr"))
        var_of_mean = read_exr_rgb(os.path.join(cache_dir, tag + "_variance.exr")).reshape(h, w)
        m2 = var_of_mean * spp * (spp - 1)
        if spp >= min_spp:
            return mean, spp, meta["std_error"]
    extra = min_spp - spp
    r = render_frame(scene, RenderSettings(w, h, samples=extra, max_bounces=bounces, seed=424242 + spp))
    img = r.passes["Combined"][..., :3].astype(np.float64)
    var_b = r.film.luminance_variance().astype(np.float64) * extra * (extra - 1)   # sum of squares of the batch
    if mean is None:
        mean, m2 = img, var_b
    else:   # Chan et al.'s parallel merge of two (mean, M2) batches, on luminance for the variance
        lum = lambda x: 0.2126 * x[..., 0] + 0.7152 * x[..., 1] + 0.0722 * x[..., 2]  # noqa: E731
        delta = lum(img) - lum(mean)
        m2 = m2 + var_b + delta ** 2 * spp * extra / (spp + extra)
        mean = (mean * spp + img * extra) / (spp + extra)
    spp += extra
    var_of_mean = m2 / (spp * (spp - 1))
    lum_mean = 0.2126 * mean[..., 0] + 0.7152 * mean[..., 1] + 0.0722 * mean[..., 2]
    std_error = float(np.sqrt(np.mean(var_of_mean)) / np.sqrt(np.mean(lum_mean ** 2)))
    write_exr(os.path.join(cache_dir, tag + ".exr"), mean)
    write_exr(os.path.join(cache_dir, tag + "_variance.exr"), var_of_mean)
    with open(meta_p, "w") as f:
        json.dump({"scene": name, "spp": spp, "seed": 424242, "std_error": std_error, "width": w, "height": h,
                   "bounces": bounces, "frame": scene.frame}, f, indent=1)
    return mean, spp, std_error


def cycles_render(blend, frame, w, h, bounces, samples=None, time_limit=0.0, seed=0):
    import blender_harness as bh
    sc = bh.open_scene(blend)
    sc.render.resolution_x, sc.render.resolution_y = w, h
    bh.configure_cycles(sc, samples or 1 << 20, bounces, seed=seed, time_limit=time_limit, threads=os.cpu_count() or 2)
    t0 = time.perf_counter()
    img = bh.render_still(sc, frame=frame)["Combined"]
    return img[..., :3].astype(np.float64), time.perf_counter() - t0


# -- the study ----------------------------------------------------------------------------------------
def methods(quick):
    """(label, family, kwargs) of the ReSTIR GI variants."""
    m = [("ReSTIR GI", dict()),
         ("ReSTIR GI biased", dict(restir_unbiased=False)),
         ("ReSTIR GI initial only", dict(restir_temporal=False, restir_spatial_passes=0)),
         ("ReSTIR GI temporal only", dict(restir_spatial_passes=0)),
         ("ReSTIR GI spatial only", dict(restir_temporal=False))]
    if not quick:
        m += [("ReSTIR GI M cap 5", dict(restir_m_cap=5)), ("ReSTIR GI M cap 50", dict(restir_m_cap=50)),
              ("ReSTIR GI 2 neighbours", dict(restir_neighbours=2)), ("ReSTIR GI 10 neighbours", dict(restir_neighbours=10)),
              ("ReSTIR GI 2 spatial passes", dict(restir_spatial_passes=2)),
              ("ReSTIR GI 2 chains", dict(samples=2)), ("ReSTIR GI 4 chains", dict(samples=4))]
    return m


def scene_path(name_or_path: str) -> str:
    if name_or_path.endswith(".blend"):
        return os.path.abspath(name_or_path)
    return os.path.join(ROOT, "blend_scenes", name_or_path + ".blend")


def study_scene(path, a, out, rows, frame_rows, progress):
    blend = path
    name = os.path.splitext(os.path.basename(path))[0]
    w, h = a.width, a.height
    bounces = 4
    f0, f1 = a.frames
    frames = export_frames(blend, range(f0, f1 + 1))
    last = frames[-1]
    # Path tracing budgets.
    pt_spp = [1, 2, 4, 8] if a.quick else [1, 2, 4, 8, 16, 32]
    results = {}            # label -> list over seeds of (image, seconds)

    def add(label, budget, seed, img, seconds, extra=None):
        results.setdefault((label, budget), []).append((img, seconds, extra or {}))

    for spp in pt_spp:
        for k in range(a.seeds):
            r = path_trace(last, w, h, spp, 1000 + 17 * k + spp, bounces)
            add("Path tracing", f"{spp} spp", k, r.passes["Combined"][..., :3], render_seconds(r.stats),
                {"stages": r.stats["stages"]})
            progress.step(f"{name}: path tracing {spp} spp")
    per_frame = {}
    for label, kw in methods(a.quick):
        for k in range(a.seeds):
            seq = restir_sequence(frames, w, h, 2000 + 31 * k, bounces, **kw)
            r = seq[-1]
            add(label, f"frame {last.frame}", k, r.passes["Combined"][..., :3], render_seconds(r.stats),
                {"stages": r.stats["stages"], "effects": r.stats["effects"]})
            if label == "ReSTIR GI":
                per_frame.setdefault(k, [(fr.frame, res.passes["Combined"][..., :3], render_seconds(res.stats))
                                         for fr, res in zip(frames, seq)])
            progress.step(f"{name}: {label}")
    # Smallest error -> reference quality gate.
    ref_spp = a.reference_spp
    ref, spp_used, se = reference(os.path.join(out, "cache"), name, last, w, h, bounces, ref_spp)
    errs = [rel_mse(img, ref) for v in results.values() for img, _, _ in v]
    while se > 0.1 * math.sqrt(min(errs)) and spp_used < 64 * ref_spp:
        need = int(spp_used * (se / (0.1 * math.sqrt(min(errs)))) ** 2 * 1.1) + 1   # SE ~ 1/sqrt(spp)
        ref, spp_used, se = reference(os.path.join(out, "cache"), name, last, w, h, bounces,
                                      min(max(need, spp_used * 2), 64 * ref_spp))
        errs = [rel_mse(img, ref) for v in results.values() for img, _, _ in v]
    progress.step(f"{name}: reference {spp_used} spp")
    # Cycles: a high-spp reference (correctness check) and equal-time runs.
    cyc_ref, cyc_ref_t = cycles_render(blend, last.frame, w, h, bounces, samples=a.cycles_reference_spp, seed=7)
    check = rel_mse(cyc_ref, ref)
    print(f"\n{name}: relMSE(our reference, Cycles reference) = {check:.5f}  "
          f"(ours {spp_used} spp, relative std error {se:.4f}; Cycles {a.cycles_reference_spp} spp)", flush=True)
    restir_t = float(np.median([s for _, s, _ in results[("ReSTIR GI", f"frame {last.frame}")]]))
    for k in range(a.seeds):
        limit = max(restir_t, 0.01)
        img, t = cycles_render(blend, last.frame, w, h, bounces, time_limit=limit, seed=50 + k)
        # Cycles' render time is its time limit (it excludes synchronisation, like our export/BVH).
        add("Cycles (equal time)", f"{limit:.3f} s limit", k, img, limit, {"wall_seconds_with_sync": t})
        progress.step(f"{name}: Cycles equal time")
    # Metrics.
    summary = []
    for (label, budget), runs in results.items():
        imgs = np.stack([r[0] for r in runs])
        secs = np.array([r[1] for r in runs])
        bvh = [r[2].get("stages", {}).get("bvh_build", 0.0) + r[2].get("stages", {}).get("flatten", 0.0) for r in runs]
        e = np.array([rel_mse(i, ref) for i in imgs])
        epp = np.array([rel_mse_per_pixel(i, ref) for i in imgs])
        fl = np.array([flip_mean(i, ref)[0] for i in imgs])
        mean_img = imgs.mean(axis=0)
        denom = np.mean(ref ** 2)
        var = float(np.mean(imgs.var(axis=0, ddof=1)) / denom) if len(imgs) > 1 else float("nan")
        # E[(mean - ref)^2] = bias^2 + variance / K: subtract the seed-mean's own variance.
        bias2 = float(max(0.0, np.mean((mean_img - ref) ** 2) / denom - (var / len(imgs) if len(imgs) > 1 else 0.0)))
        tcrit = 2.776 if len(e) == 5 else (4.303 if len(e) == 3 else 2.0)
        row = {"scene": name, "method": label, "budget": budget, "seconds": float(np.median(secs)),
               "relmse": float(np.mean(e)), "relmse_ci95": float(tcrit * e.std(ddof=1) / math.sqrt(len(e))) if len(e) > 1 else 0.0,
               "relmse_per_pixel": float(np.mean(epp)), "flip": float(np.mean(fl)), "bias2": bias2, "variance": var,
               "efficiency": float(1 / (np.mean(e) * np.median(secs))), "seeds": len(e),
               "bvh_seconds": float(np.median(bvh)), "export_seconds": EXPORT_SECONDS.get(name, 0.0)}
        summary.append(row)
        rows.append(row)
    for k, seq in per_frame.items():
        for frame, img, t in seq:
            # Per-frame error against that frame's own reference (cheap: reference cache per frame).
            fsc = frames[[s.frame for s in frames].index(frame)]
            fref, _, _ = reference(os.path.join(out, "cache"), name, fsc, w, h, bounces, a.frame_reference_spp)
            frame_rows.append({"scene": name, "seed": k, "frame": frame, "method": "ReSTIR GI", "relmse": rel_mse(img, fref),
                               "seconds": t})
    # Per-frame path tracing at ReSTIR's per-frame time (1 spp per frame is the cheapest point).
    for frame_sc in frames:
        fref, _, _ = reference(os.path.join(out, "cache"), name, frame_sc, w, h, bounces, a.frame_reference_spp)
        r = path_trace(frame_sc, w, h, max(1, int(round(restir_t / max(_pt_seconds_per_spp(results), 1e-9)))), 77, bounces)
        frame_rows.append({"scene": name, "seed": 0, "frame": frame_sc.frame, "method": "Path tracing (equal time)",
                           "relmse": rel_mse(r.passes["Combined"], fref), "seconds": render_seconds(r.stats)})
    progress.step(f"{name}: per-frame errors")
    crops(out, name, ref, results, last.frame)
    bvh = float(np.median([r["bvh_seconds"] for r in summary]))
    return summary, {"reference_spp": spp_used, "reference_std_error": se, "cycles_reference_spp": a.cycles_reference_spp,
                     "relmse_reference_vs_cycles": check, "cycles_reference_seconds": cyc_ref_t,
                     "export_seconds": EXPORT_SECONDS.get(name, 0.0), "bvh_seconds": bvh}


def _pt_seconds_per_spp(results):
    t = [(int(b.split()[0]), np.median([r[1] for r in runs])) for (l, b), runs in results.items() if l == "Path tracing"]
    return float(np.median([s / n for n, s in t]))


def crops(out, name, ref, results, frame):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    pick = [("Path tracing", "4 spp"), ("ReSTIR GI", f"frame {frame}"), ("Cycles (equal time)", None)]
    tm = lambda x: np.clip(x, 0, 1) ** (1 / 2.2)  # noqa: E731
    fig, ax = plt.subplots(2, 4, figsize=(16, 5.5))
    ax[0, 0].imshow(tm(ref))
    ax[0, 0].set_title("reference")
    ax[1, 0].axis("off")
    col = 1
    for label, budget in pick:
        key = next((k for k in results if k[0] == label and (budget is None or k[1] == budget)), None)
        if key is None:
            continue
        img = results[key][0][0]
        _, err = flip_mean(img, ref)
        ax[0, col].imshow(tm(img))
        ax[0, col].set_title(f"{label} ({key[1]})\nrelMSE {rel_mse(img, ref):.4f}", fontsize=9)
        ax[1, col].imshow(err)
        ax[1, col].set_title("FLIP error", fontsize=9)
        col += 1
    for a_ in ax.ravel():
        a_.set_xticks([])
        a_.set_yticks([])
    fig.tight_layout()
    fig.savefig(os.path.join(out, f"crops_{name}.png"), dpi=80)
    plt.close(fig)



def _label_error_axes(ax, title, xlabel, legend_size):
    """Log relMSE axis, labels, title and legend of one scene's error plot."""
    ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("relMSE")
    ax.set_title(title)
    ax.legend(fontsize=legend_size)

def plots_and_tables(out, rows, frame_rows, meta, args_line):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    with open(os.path.join(out, "raw.csv"), "w", newline="") as f:
        wr = csv.DictWriter(f, fieldnames=list(rows[0].keys()))
        wr.writeheader()
        wr.writerows(rows)
    with open(os.path.join(out, "per_frame.csv"), "w", newline="") as f:
        wr = csv.DictWriter(f, fieldnames=list(frame_rows[0].keys()))
        wr.writeheader()
        wr.writerows(frame_rows)
    scenes = sorted({r["scene"] for r in rows}, key=lambda s: SCENES.index(s) if s in SCENES else 99)
    # Error versus time, log-log, one line/marker per method, 95 % bands, slope -1 guide.
    fig, axs = plt.subplots(1, len(scenes), figsize=(6 * len(scenes), 4.5), squeeze=False)
    for ax, sc in zip(axs[0], scenes):
        rs = [r for r in rows if r["scene"] == sc]
        pt = sorted([r for r in rs if r["method"] == "Path tracing"], key=lambda r: r["seconds"])
        t = np.array([r["seconds"] for r in pt])
        e = np.array([r["relmse"] for r in pt])
        ci = np.array([r["relmse_ci95"] for r in pt])
        ax.plot(t, e, "o-", label="Path tracing")
        ax.fill_between(t, np.maximum(e - ci, e * 0.05), e + ci, alpha=0.2)
        if len(t):
            ax.plot(t, e[0] * t[0] / t, "k--", lw=0.8, label="slope -1")
        for r in rs:
            if r["method"] == "Path tracing":
                continue
            ax.errorbar([r["seconds"]], [r["relmse"]], yerr=[[min(r["relmse_ci95"], r["relmse"] * 0.95)], [r["relmse_ci95"]]],
                        fmt="s" if "Cycles" in r["method"] else "^", label=r["method"], capsize=3)
        ax.set_xscale("log")
        _label_error_axes(ax, sc, "render seconds (export and BVH excluded)", 6)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "error_vs_time.png"), dpi=90)
    plt.close(fig)
    # Error per frame (how fast history pays off).
    fig, axs = plt.subplots(1, len(scenes), figsize=(6 * len(scenes), 3.5), squeeze=False)
    for ax, sc in zip(axs[0], scenes):
        for method in ("ReSTIR GI", "Path tracing (equal time)"):
            rs = [r for r in frame_rows if r["scene"] == sc and r["method"] == method]
            fr = sorted({r["frame"] for r in rs})
            ax.plot(fr, [np.mean([r["relmse"] for r in rs if r["frame"] == f]) for f in fr], "o-", label=method)
        _label_error_axes(ax, sc, "frame", 7)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "error_per_frame.png"), dpi=90)
    plt.close(fig)
    # Equal-time table: ReSTIR GI's time as the budget; PT's equal-error time by log-log interpolation.
    lines = ["| scene | method | seconds | relMSE ±95% | per-pixel relMSE | FLIP | bias² | variance | efficiency | "
             "PT time for equal relMSE | speed-up over PT |", "|" + "---|" * 11]
    eq_rows = []
    for sc in scenes:
        rs = [r for r in rows if r["scene"] == sc]
        pt = sorted([r for r in rs if r["method"] == "Path tracing"], key=lambda r: r["seconds"])
        lt, le = np.log([r["seconds"] for r in pt]), np.log([r["relmse"] for r in pt])
        slope, icpt = np.polyfit(lt, le, 1)
        for r in sorted(rs, key=lambda r: (r["method"] != "ReSTIR GI", r["method"])):
            if r["method"] == "Path tracing" and r["budget"] not in ("4 spp", "8 spp"):
                continue
            t_eq = float(np.exp((math.log(r["relmse"]) - icpt) / slope)) if slope < 0 else float("nan")
            speed = t_eq / r["seconds"] if r["seconds"] > 0 else float("nan")
            eq = dict(r, pt_equal_error_seconds=t_eq, speedup_over_pt=speed)
            eq_rows.append(eq)
            lines.append(f"| {sc} | {r['method']} ({r['budget']}) | {r['seconds']:.3f} | {r['relmse']:.4f} ± {r['relmse_ci95']:.4f} | "
                         f"{r['relmse_per_pixel']:.4f} | {r['flip']:.4f} | {r['bias2']:.5f} | {r['variance']:.4f} | "
                         f"{r['efficiency']:.1f} | {t_eq:.3f} | {speed:.2f}× |")
    with open(os.path.join(out, "equal_time.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    with open(os.path.join(out, "equal_time.csv"), "w", newline="") as f:
        wr = csv.DictWriter(f, fieldnames=list(eq_rows[0].keys()))
        wr.writeheader()
        wr.writerows(eq_rows)
    # Per-stage time breakdown of the ReSTIR GI variants and path tracing.
    fig, ax = plt.subplots(figsize=(8, 4))
    data = meta.get("stages", {})
    keys = sorted({k for v in data.values() for k in v})
    names = list(data)
    bottom = np.zeros(len(names))
    for k in keys:
        vals = np.array([data[n].get(k, 0.0) for n in names])
        ax.barh(names, vals, left=bottom, label=k)
        bottom += vals
    ax.set_xlabel("seconds per frame")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "stage_times.png"), dpi=90)
    plt.close(fig)
    with open(os.path.join(out, "effects.md"), "w") as f:
        f.write("| scene | effects of the plan | forced on | seconds with the plan | seconds forced | same image |\n"
                "|---|---|---|---|---|---|\n")
        for row in meta.get("effects", []):
            f.write(f"| {row['scene']} | {', '.join(row['effects'])} | {row['forced']} | {row['auto']:.3f} | "
                    f"{row['forced_seconds']:.3f} | {row['same']} |\n")
    with open(os.path.join(out, "study.json"), "w") as f:
        json.dump({"command": args_line, "cores": os.cpu_count(), "references": meta.get("references", {})}, f, indent=1)


def effects_table(path, a):
    """Cost of each effect the plan leaves out: time with it forced on (alone, then all together),
    and whether the image stayed the same (it must: a stage with nothing to do adds exactly zero)."""
    from restir_gi_core import RenderSettings, render_frame
    from restir_gi_core.effects import EffectsPlan
    name = os.path.splitext(os.path.basename(path))[0]
    sc = export_frames(path, [a.frames[0]])[0]
    s = RenderSettings(a.width, a.height, samples=4, max_bounces=4, seed=3)
    auto = render_frame(sc, s)
    base_t = render_seconds(auto.stats)
    rows = []
    absent = [n for n in EffectsPlan.everything().names() if n not in auto.stats["effects"]]
    for n in absent + ["(all)"]:
        kw = {"force_all_effects": True} if n == "(all)" else {"force_effects": (n,)}
        r = render_frame(sc, RenderSettings(**{**s.as_dict(), **kw}))
        rows.append({"scene": name, "effects": auto.stats["effects"], "forced": n, "auto": base_t,
                     "forced_seconds": render_seconds(r.stats),
                     "same": bool(np.array_equal(auto.passes["Combined"], r.passes["Combined"]))})
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(prog="build.py study")
    ap.add_argument("scenes", nargs="*", help="bundled scene names or .blend paths (default: the bundled scenes)")
    ap.add_argument("--frames", default=None, help="frame range A-B (ReSTIR GI history builds over it)")
    ap.add_argument("--resolution", default=None, help="WxH")
    ap.add_argument("--seeds", type=int, default=None)
    ap.add_argument("--quick", action="store_true", help="small images, few budgets: a few minutes")
    ap.add_argument("--out", default=os.path.join(ROOT, "docs", "study"))
    ap.add_argument("--report-only", action="store_true", help="rewrite the markdown report from DIR's outputs")
    a = ap.parse_args(argv)
    if a.report_only:
        write_report(a.out, os.path.join(ROOT, "docs", "accuracy_vs_time.md")
                     if os.path.abspath(a.out) == os.path.join(ROOT, "docs", "study") else os.path.join(a.out, "accuracy_vs_time.md"))
        return 0
    sys.path.insert(0, os.path.join(ROOT, "tests"))
    a.width, a.height = (int(v) for v in (a.resolution or ("48x27" if a.quick else "64x36")).lower().split("x"))
    f = a.frames or ("1-4" if a.quick else "1-8")
    a.frames = tuple(int(v) for v in f.split("-")) if "-" in f else (int(f), int(f))
    a.seeds = a.seeds or (3 if a.quick else 5)
    a.reference_spp = 256 if a.quick else 1024
    a.frame_reference_spp = 64 if a.quick else 256
    a.cycles_reference_spp = 1024 if a.quick else 4096
    paths = [scene_path(s) for s in a.scenes] or [scene_path(n) for n in (["cornell_box", "animation"] if a.quick else SCENES)]
    for p in paths:
        if not os.path.isfile(p):
            print(f"error: scene file not found: {p}", file=sys.stderr)
            return 2
    names = [os.path.splitext(os.path.basename(p))[0] for p in paths]
    os.makedirs(a.out, exist_ok=True)
    per_scene = len(([1, 2, 4, 8] if a.quick else [1, 2, 4, 8, 16, 32])) * a.seeds + len(methods(a.quick)) * a.seeds + a.seeds + 2
    progress = Progress(per_scene * len(names))
    rows, frame_rows, meta = [], [], {"references": {}, "stages": {}, "effects": []}
    t0 = time.perf_counter()
    for path, name in zip(paths, names):
        summary, refs = study_scene(path, a, a.out, rows, frame_rows, progress)
        meta["references"][name] = refs
        meta["effects"].extend(effects_table(path, a))
    progress.close()
    # Stage breakdown from one ReSTIR GI and one PT run of the last scene.
    from restir_gi_core import RenderSettings, render_frame  # noqa: F401
    sc_frames = export_frames(paths[-1], range(a.frames[0], a.frames[1] + 1))
    seq = restir_sequence(sc_frames, a.width, a.height, 5, 4)
    meta["stages"]["ReSTIR GI"] = {k: v for k, v in seq[-1].stats["stages"].items() if k not in ("flatten", "bvh_build")}
    pt = path_trace(sc_frames[-1], a.width, a.height, 4, 5, 4)
    meta["stages"]["Path tracing 4 spp"] = {k: v for k, v in pt.stats["stages"].items() if k not in ("flatten", "bvh_build")}
    plots_and_tables(a.out, rows, frame_rows, meta, ("python3 build.py study " + " ".join(
        argv if argv is not None else sys.argv[1:])).strip())
    doc = (os.path.join(ROOT, "docs", "accuracy_vs_time.md") if os.path.abspath(a.out) == os.path.join(ROOT, "docs", "study")
           else os.path.join(a.out, "accuracy_vs_time.md"))
    write_report(a.out, doc)
    print(f"study written to {a.out} ({doc}) in {time.perf_counter() - t0:.0f} s")
    return 0



def write_report(out, doc_path):
    """docs/accuracy_vs_time.md from the study's own outputs (so the doc is what the command produced)."""
    with open(os.path.join(out, "study.json")) as f:
        info = json.load(f)
    with open(os.path.join(out, "equal_time.csv")) as f:
        eq = list(csv.DictReader(f))
    rel = os.path.relpath(out, os.path.dirname(doc_path))
    L = ["# Accuracy versus time", "",
         f"Produced by `{info['command']}` on a machine with {info['cores']} cores; every number and figure below",
         f"comes from that run (raw numbers: [`{rel}/raw.csv`]({rel}/raw.csv), [`{rel}/per_frame.csv`]({rel}/per_frame.csv)).",
         "Render time excludes export and BVH build, which are listed apart (per frame, medians):"
         + "".join(f" {sc}: export {r.get('export_seconds', 0):.4f} s, BVH {r.get('bvh_seconds', 0):.4f} s;"
                   for sc, r in info["references"].items())
         + " Cycles' time is its `time_limit` (which excludes synchronisation).",
         "relMSE := mean((img − ref)²) / mean(ref²) over pixels and RGB; the reference is our path tracer at high spp.", "",
         "## References (the correctness check)", "",
         "| scene | our reference spp | its relative std error | Cycles reference spp | relMSE(ours, Cycles) |",
         "|---|---|---|---|---|"]
    for sc, r in info["references"].items():
        L.append(f"| {sc} | {r['reference_spp']} | {r['reference_std_error']:.4f} | {r['cycles_reference_spp']} | "
                 f"{r['relmse_reference_vs_cycles']:.5f} |")
    L += ["", "## Error versus time", "", f"![error versus time]({rel}/error_vs_time.png)", "",
          "Path tracing is a line over its spp budgets (95 % band over the seeds); each ReSTIR GI variant is one point: its",
          "last frame after the history of the previous frames; the dashed line is slope −1 (an unbiased estimator's MSE × time",
          "stays constant).", "", "## Equal-time table", ""]
    with open(os.path.join(out, "equal_time.md")) as f:
        L.append(f.read())
    L += ["*PT time for equal relMSE* interpolates the path tracer's log-log error curve; *speed-up over PT* is that time",
          "divided by the method's time (> 1: the method is more efficient than path tracing).", "", "## Reading guide", ""]
    for sc in info["references"]:
        r = next((row for row in eq if row["scene"] == sc and row["method"] == "ReSTIR GI"), None)
        c = next((row for row in eq if row["scene"] == sc and row["method"].startswith("Cycles")), None)
        if r:
            L.append(f"- **{sc}**: {float(r['seconds']):.3f} s of ReSTIR GI (relMSE {float(r['relmse']):.4f}) equals "
                     f"{float(r['pt_equal_error_seconds']):.3f} s of our path tracing: ReSTIR GI / PT efficiency "
                     f"{float(r['speedup_over_pt']):.2f}×." + (
                         f" Cycles in {float(c['seconds']):.3f} s reaches relMSE {float(c['relmse']):.4f} "
                         f"(Cycles / PT {float(c['speedup_over_pt']):.1f}×; ReSTIR GI / Cycles "
                         f"{float(r['speedup_over_pt']) / float(c['speedup_over_pt']):.3f}×)." if c else ""))
    L += ["", "## Error per frame of the animation", "", f"![error per frame]({rel}/error_per_frame.png)", "",
          "## Crops and FLIP maps", ""]
    for sc in info["references"]:
        L.append(f"![{sc}]({rel}/crops_{sc}.png)")
    L += ["", "## Time per stage", "", f"![stage times]({rel}/stage_times.png)", "", "## Effects plan", ""]
    with open(os.path.join(out, "effects.md")) as f:
        L.append(f.read())
    with open(doc_path, "w") as f:
        f.write("\n".join(L) + "\n")


if __name__ == "__main__":
    sys.exit(main())
