"""The study's tables (CSV and markdown), its study.json, and docs/accuracy_vs_time.md, which is
written from those outputs only, so the document says exactly what the command measured."""
from __future__ import annotations

import csv
import json
import math
import os

from .methods import scene_order
from .metrics import equal_error_seconds


def _csv(path, rows):
    with open(path, "w", newline="") as f:
        wr = csv.DictWriter(f, fieldnames=list(rows[0].keys()))
        wr.writeheader()
        wr.writerows(rows)


def equal_sample_ratio(row, pt1) -> float:
    """The ReSTIR papers' equal-sample metric: relMSE(path tracing at 1 spp) / relMSE(the method), for
    a ReSTIR row with one reservoir chain per pixel and no denoiser (nan for any other row)."""
    if pt1 is None or not row["method"].startswith("ReSTIR") or row.get("chains") != 1 or row.get("denoise_seconds", 0) > 0:
        return float("nan")
    return pt1["relmse"] / row["relmse"]


def equal_time_rows(rows) -> list:
    """Every method's row with the path tracer's time for the same relMSE (log-log fit over its
    budgets), the speed-up over path tracing (that time / the method's time) and the equal-sample
    ratio against path tracing at 1 spp (equal_sample_ratio)."""
    out = []
    for sc in scene_order(rows):
        rs = [r for r in rows if r["scene"] == sc]
        pt = sorted([r for r in rs if r["method"] == "Path tracing"], key=lambda r: r["seconds"])
        pt1 = next((r for r in pt if r["budget"] == "1 spp"), None)
        for r in sorted(rs, key=lambda r: (r["method"] != "ReSTIR GI", r["method"])):
            if r["method"] == "Path tracing" and r["budget"] not in ("4 spp", "8 spp"):
                continue
            t_eq = equal_error_seconds(pt, r["relmse"])
            out.append(dict(r, pt_equal_error_seconds=t_eq,
                            speedup_over_pt=t_eq / r["seconds"] if r["seconds"] > 0 else float("nan"),
                            equal_sample_vs_pt1=equal_sample_ratio(r, pt1)))
    return out


def summary(eq_rows) -> dict:
    """Per scene: ReSTIR GI's and Cycles' efficiency over our path tracer, and ReSTIR GI over Cycles
    (ratios of equal-error times; > 1 means more efficient); ReSTIR DI + GI's too; the equal-sample
    ratios against path tracing at 1 spp (equal_sample: every ReSTIR row with 1 chain); and the
    denoised rows' relMSE and seconds (denoise included)."""
    out = {}
    for sc in scene_order(eq_rows):
        by = {row["method"]: row for row in eq_rows if row["scene"] == sc}
        r, c = by.get("ReSTIR GI"), by.get("Cycles (equal time)")
        if r is None:
            continue
        s = {"restir_seconds": r["seconds"], "restir_relmse": r["relmse"], "restir_over_pt": r["speedup_over_pt"],
             "restir_equal_sample": r["equal_sample_vs_pt1"]}
        if c is not None:
            s.update(cycles_seconds=c["seconds"], cycles_relmse=c["relmse"], cycles_over_pt=c["speedup_over_pt"],
                     restir_over_cycles=r["speedup_over_pt"] / c["speedup_over_pt"])
        d = by.get("ReSTIR DI + GI")
        if d is not None:
            s.update(restir_di_seconds=d["seconds"], restir_di_relmse=d["relmse"], restir_di_over_pt=d["speedup_over_pt"],
                     restir_di_equal_sample=d["equal_sample_vs_pt1"])
        for key, label in (("restir_oidn", "ReSTIR GI + OIDN"), ("cycles_oidn", "Cycles + OIDN (equal time)")):
            if label in by:
                s.update({f"{key}_seconds": by[label]["seconds"], f"{key}_relmse": by[label]["relmse"],
                          f"{key}_denoise_seconds": by[label]["denoise_seconds"]})
        s["equal_sample"] = {m: row["equal_sample_vs_pt1"] for m, row in by.items()
                             if math.isfinite(row["equal_sample_vs_pt1"])}
        out[sc] = s
    return out


def write_tables(out, rows, frame_rows, meta, command):
    """raw.csv, per_frame.csv, equal_time.md/.csv, effects.md and study.json in `out`."""
    _csv(os.path.join(out, "raw.csv"), rows)
    _csv(os.path.join(out, "per_frame.csv"), frame_rows)
    eq = equal_time_rows(rows)
    _csv(os.path.join(out, "equal_time.csv"), eq)
    lines = ["| scene | method | seconds | of which denoise | relMSE ±95% | per-pixel relMSE | FLIP | bias² | variance | "
             "efficiency | PT time for equal relMSE | speed-up over PT | equal samples: relMSE(PT 1 spp) / relMSE |",
             "|" + "---|" * 13]
    for r in eq:
        es = r["equal_sample_vs_pt1"]
        lines.append(f"| {r['scene']} | {r['method']} ({r['budget']}) | {r['seconds']:.3f} | "
                     f"{r['denoise_seconds']:.3f} | {r['relmse']:.4f} ± "
                     f"{r['relmse_ci95']:.4f} | {r['relmse_per_pixel']:.4f} | {r['flip']:.4f} | {r['bias2']:.5f} | "
                     f"{r['variance']:.4f} | {r['efficiency']:.1f} | {r['pt_equal_error_seconds']:.3f} | "
                     f"{r['speedup_over_pt']:.2f}× | {f'{es:.2f}×' if math.isfinite(es) else '–'} |")
    with open(os.path.join(out, "equal_time.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    with open(os.path.join(out, "effects.md"), "w") as f:
        f.write("| scene | effects of the plan | forced on | seconds with the plan | seconds forced | same image |\n"
                "|---|---|---|---|---|---|\n")
        for row in meta.get("effects", []):
            f.write(f"| {row['scene']} | {', '.join(row['effects'])} | {row['forced']} | {row['auto']:.3f} | "
                    f"{row['forced_seconds']:.3f} | {row['same']} |\n")
    with open(os.path.join(out, "study.json"), "w") as f:
        json.dump({"command": command, "cores": os.cpu_count(), "seconds": meta.get("seconds"),
                   "settings": meta.get("settings", {}), "references": meta.get("references", {}),
                   "summary": summary(eq)}, f, indent=1)


def _x(v, digits=2) -> str:
    """A ratio as '1.23×', '–' where it is missing or not finite."""
    return f"{v:.{digits}f}×" if isinstance(v, (int, float)) and math.isfinite(v) else "–"


def _f(v, digits=4) -> str:
    return f"{v:.{digits}f}" if isinstance(v, (int, float)) and math.isfinite(v) else "–"


def _e(v) -> str:
    return f"{v:.1e}" if isinstance(v, (int, float)) and math.isfinite(v) else "–"


def write_report(out, doc_path):
    """docs/accuracy_vs_time.md from the study's own outputs in `out`."""
    with open(os.path.join(out, "study.json")) as f:
        info = json.load(f)
    rel = os.path.relpath(out, os.path.dirname(doc_path))
    st = info.get("settings", {})
    refs, summ = info["references"], info["summary"]
    denoised = any("restir_oidn_relmse" in s or "cycles_oidn_relmse" in s for s in summ.values())
    L = ["# Accuracy versus time", "",
         f"Produced by `{info['command']}` on a machine with {info['cores']} cores"
         + (f" in {info['seconds']:.0f} s" if info.get("seconds") else "")
         + (f", at {st['resolution']}, frames {st['frames'][0]}–{st['frames'][1]}, {st['seeds']} seeds per method"
            if {"resolution", "frames", "seeds"} <= set(st) else "") + "; every number and figure below",
         f"comes from that run (raw numbers: [`{rel}/raw.csv`]({rel}/raw.csv), [`{rel}/per_frame.csv`]({rel}/per_frame.csv)).",
         "Render time excludes export and BVH build, which are listed apart (per frame, medians):"
         + "".join(f" {sc}: export {r.get('export_seconds', 0):.4f} s, BVH {r.get('bvh_seconds', 0):.4f} s;"
                   for sc, r in refs.items())
         + " Our seconds are the median of " + str(st.get("timing_repeats", 1)) + " renders of the measured frame"
         " (the same image each time)"
         + (", the repeats in rounds over all of a scene's timed renders, each round in a new random order, so that"
            " a row's renders fall at scattered moments; the machine's timing noise still moves rows of the same cost"
            " apart" if st.get("timing_repeats", 1) > 1 else "")
         + "; Cycles' time is its `time_limit` (which excludes synchronisation)"
         + (", and its image, for each seed, the one of median error of " + str(st.get("timing_repeats", 1))
            + " renders at that limit (the same seed: they differ in how many samples fit in)"
            if st.get("timing_repeats", 1) > 1 else "") + ".",
         "relMSE := mean((img − ref)²) / mean(ref²) over pixels and RGB; the reference is our path tracer at high spp."]
    if denoised:
        L += ["The denoised rows (*+ OIDN*) count the denoiser in their seconds (the *of which denoise* column): OIDN",
              "through Blender's compositor Denoise node (its defaults) on the renderer's own Denoising Albedo and Normal.",
              "ReSTIR GI + OIDN is ReSTIR GI's last frame rendered with those passes (their cost is in its render time).",
              "Cycles + OIDN is Cycles' own OIDN denoiser on the samples of the same time limit as *Cycles (equal time)*, whose",
              "image is the noisy one of the same render; its denoise time is that of the compositor's filter on the same",
              "inputs, which reproduces Cycles' output (relMSE between the two in the references table)."]
    variants = st.get("variants")
    if variants:
        L += ["", "## Methods", "", "The ReSTIR rows and the settings they change from the defaults (`RenderSettings`):", "",
              "| method | settings |", "|---|---|"]
        for label, kw in variants.items():
            L.append(f"| {label} | {', '.join(f'`{k}={v}`' for k, v in kw.items()) or 'defaults'} |")
        L += ["", "ReSTIR DI on/off × GI reuse on/off: *ReSTIR GI* (GI reuse, DI off), *ReSTIR DI + GI*, *ReSTIR DI only* and",
              "*ReSTIR GI initial only* (no reuse).  DI's temporal reuse runs only where GI's does (both need the previous",
              "frame's history, which `restir_temporal` gates), so *ReSTIR DI only* reuses light samples through DI's spatial",
              "pass alone.  The DI rows trace one direct-light camera path per chain (`restir_direct_samples=1`: DI replaces",
              "that path's share), the others "
              + (f"`restir_direct_samples={st['default_direct_samples']}` (the default) unless the table gives another."
                 if "default_direct_samples" in st
                 else "the default `restir_direct_samples`.")]
    L += ["", "## Summary", "",
          "Efficiency ratios of equal-error times (> 1: the first is more efficient); *equal samples*: relMSE(path tracing at",
          "1 spp) / relMSE(the method) on the same frame, the ReSTIR papers' metric, for the rows with one chain per pixel"
          + (" (not a cost comparison: the chain traces more rays than one path, see *Methods*)" if variants else "") + ":", "",
          "| scene | ReSTIR GI / path tracing | ReSTIR DI + GI / path tracing | Cycles / path tracing | ReSTIR GI / Cycles | "
          "equal samples: ReSTIR GI | equal samples: ReSTIR DI + GI |"
          + (" relMSE ReSTIR GI + OIDN | relMSE Cycles + OIDN |" if denoised else ""),
          "|---|---|---|---|---|---|---|" + ("---|---|" if denoised else "")]
    for sc, s in summ.items():
        line = (f"| {sc} | {_x(s['restir_over_pt'])} | {_x(s.get('restir_di_over_pt'))} | {_x(s.get('cycles_over_pt'))} | "
                f"{_x(s.get('restir_over_cycles'))} | {_x(s.get('restir_equal_sample'))} | {_x(s.get('restir_di_equal_sample'))} |")
        if denoised:
            line += (f" {_f(s.get('restir_oidn_relmse'))} ({_f(s.get('restir_oidn_seconds'), 3)} s) | "
                     f"{_f(s.get('cycles_oidn_relmse'))} ({_f(s.get('cycles_oidn_seconds'), 3)} s) |")
        L.append(line)
    L += ["", "## References (the correctness check)", "",
          "| scene | our reference spp | its relative std error | Cycles reference spp | relMSE(ours, Cycles) |"
          " std error² / smallest undenoised relMSE |"
          + (" std error² / relMSE of ReSTIR GI + OIDN | relMSE(Cycles' OIDN, compositor's OIDN) |" if denoised else ""),
          "|---|---|---|---|---|---|" + ("---|---|" if denoised else "")]
    for sc, r in refs.items():
        line = (f"| {sc} | {r['reference_spp']} | {r['reference_std_error']:.4f} | {r['cycles_reference_spp']} | "
                f"{r['relmse_reference_vs_cycles']:.5f} | {_f(r.get('reference_noise_share'), 4)} |")
        if denoised:
            d = summ.get(sc, {}).get("restir_oidn_relmse")
            share = r["reference_std_error"] ** 2 / d if isinstance(d, (int, float)) and d > 0 else float("nan")
            line += f" {_f(share, 3)} | {_e(r.get('relmse_cycles_oidn_vs_compositor_oidn'))} |"
        L.append(line)
    L += ["", "Our reference gets samples (up to 64× its first count, or the command's --max-reference-spp) until its relative std error is at most 1/10 of the"
          " smallest relative RMSE of the undenoised runs: its own noise, which every relMSE includes, is then at most 1 % of"
          " theirs (the *std error² / smallest undenoised relMSE* column)"
          + ("; the denoised runs' error is far smaller, and *std error² / relMSE of ReSTIR GI + OIDN* is the share of that"
             " row's relMSE that is the reference's noise." if denoised else "."),
          "", "## Error versus time", "", f"![error versus time]({rel}/error_vs_time.png)", "",
          "Path tracing is a line over its spp budgets (95 % band over the seeds); each other method is one point (ReSTIR: its",
          "last frame after the history of the previous frames); the dashed line is slope −1 (an unbiased estimator's MSE × time",
          "stays constant).", "", "## Equal-time table", ""]
    with open(os.path.join(out, "equal_time.md")) as f:
        L.append(f.read())
    L += ["*PT time for equal relMSE* interpolates the path tracer's log-log error curve; *speed-up over PT* is that time",
          "divided by the method's time (> 1: the method is more efficient than path tracing); *equal samples* is",
          "relMSE(path tracing at 1 spp) / relMSE(the method), for the ReSTIR rows with one chain per pixel and no denoiser.",
          "", "## Reading guide", ""]
    for sc, s in summ.items():
        line = (f"- **{sc}**: {s['restir_seconds']:.3f} s of ReSTIR GI (relMSE {s['restir_relmse']:.4f}) is worth "
                f"{s['restir_over_pt']:.2f}× its time in our path tracing.")
        if "cycles_over_pt" in s:
            line += (f" Cycles in {s['cycles_seconds']:.3f} s reaches relMSE {s['cycles_relmse']:.4f} "
                     f"(Cycles / path tracing {s['cycles_over_pt']:.2f}×; ReSTIR GI / Cycles {s['restir_over_cycles']:.2f}×).")
        if "restir_di_relmse" in s:
            line += (f" With ReSTIR DI: {s['restir_di_seconds']:.3f} s, relMSE {s['restir_di_relmse']:.4f} "
                     f"({_x(s['restir_di_over_pt'])} over path tracing).")
        if "restir_equal_sample" in s:
            line += f" At equal samples, relMSE(path tracing 1 spp) / relMSE(ReSTIR GI) = {_x(s['restir_equal_sample'])}."
        if "restir_oidn_relmse" in s and "cycles_oidn_relmse" in s:
            line += (f" Denoised: ReSTIR GI + OIDN relMSE {s['restir_oidn_relmse']:.4f} in {s['restir_oidn_seconds']:.3f} s, "
                     f"Cycles + OIDN {s['cycles_oidn_relmse']:.4f} in {s['cycles_oidn_seconds']:.3f} s.")
        L.append(line)
    L += ["", "## Error per frame of the animation", "", f"![error per frame]({rel}/error_per_frame.png)", "",
          "## Crops and FLIP maps", ""]
    for sc in refs:
        L.append(f"![{sc}]({rel}/crops_{sc}.png)")
    L += ["", "## Time per stage", "", f"![stage times]({rel}/stage_times.png)", "", "## Effects plan", ""]
    with open(os.path.join(out, "effects.md")) as f:
        L.append(f.read())
    with open(doc_path, "w") as f:
        f.write("\n".join(L) + "\n")
