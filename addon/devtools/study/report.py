"""The study's tables (CSV and markdown), its study.json, and docs/accuracy_vs_time.md, which is
written from those outputs only, so the document says exactly what the command measured."""
from __future__ import annotations

import csv
import json
import os

from .methods import scene_order
from .metrics import equal_error_seconds


def _csv(path, rows):
    with open(path, "w", newline="") as f:
        wr = csv.DictWriter(f, fieldnames=list(rows[0].keys()))
        wr.writeheader()
        wr.writerows(rows)


def equal_time_rows(rows) -> list:
    """Every method's row with the path tracer's time for the same relMSE (log-log fit over its
    budgets) and the speed-up over path tracing (that time / the method's time)."""
    out = []
    for sc in scene_order(rows):
        rs = [r for r in rows if r["scene"] == sc]
        pt = sorted([r for r in rs if r["method"] == "Path tracing"], key=lambda r: r["seconds"])
        for r in sorted(rs, key=lambda r: (r["method"] != "ReSTIR GI", r["method"])):
            if r["method"] == "Path tracing" and r["budget"] not in ("4 spp", "8 spp"):
                continue
            t_eq = equal_error_seconds(pt, r["relmse"])
            out.append(dict(r, pt_equal_error_seconds=t_eq,
                            speedup_over_pt=t_eq / r["seconds"] if r["seconds"] > 0 else float("nan")))
    return out


def summary(eq_rows) -> dict:
    """Per scene: ReSTIR GI's and Cycles' efficiency over our path tracer, and ReSTIR GI over Cycles
    (ratios of equal-error times; > 1 means more efficient)."""
    out = {}
    for sc in scene_order(eq_rows):
        r = next((row for row in eq_rows if row["scene"] == sc and row["method"] == "ReSTIR GI"), None)
        c = next((row for row in eq_rows if row["scene"] == sc and row["method"].startswith("Cycles")), None)
        if r is None:
            continue
        s = {"restir_seconds": r["seconds"], "restir_relmse": r["relmse"], "restir_over_pt": r["speedup_over_pt"]}
        if c is not None:
            s.update(cycles_seconds=c["seconds"], cycles_relmse=c["relmse"], cycles_over_pt=c["speedup_over_pt"],
                     restir_over_cycles=r["speedup_over_pt"] / c["speedup_over_pt"])
        out[sc] = s
    return out


def write_tables(out, rows, frame_rows, meta, command):
    """raw.csv, per_frame.csv, equal_time.md/.csv, effects.md and study.json in `out`."""
    _csv(os.path.join(out, "raw.csv"), rows)
    _csv(os.path.join(out, "per_frame.csv"), frame_rows)
    eq = equal_time_rows(rows)
    _csv(os.path.join(out, "equal_time.csv"), eq)
    lines = ["| scene | method | seconds | relMSE ±95% | per-pixel relMSE | FLIP | bias² | variance | efficiency | "
             "PT time for equal relMSE | speed-up over PT |", "|" + "---|" * 11]
    for r in eq:
        lines.append(f"| {r['scene']} | {r['method']} ({r['budget']}) | {r['seconds']:.3f} | {r['relmse']:.4f} ± "
                     f"{r['relmse_ci95']:.4f} | {r['relmse_per_pixel']:.4f} | {r['flip']:.4f} | {r['bias2']:.5f} | "
                     f"{r['variance']:.4f} | {r['efficiency']:.1f} | {r['pt_equal_error_seconds']:.3f} | "
                     f"{r['speedup_over_pt']:.2f}× |")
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
                   "references": meta.get("references", {}), "summary": summary(eq)}, f, indent=1)


def write_report(out, doc_path):
    """docs/accuracy_vs_time.md from the study's own outputs in `out`."""
    with open(os.path.join(out, "study.json")) as f:
        info = json.load(f)
    rel = os.path.relpath(out, os.path.dirname(doc_path))
    L = ["# Accuracy versus time", "",
         f"Produced by `{info['command']}` on a machine with {info['cores']} cores"
         + (f" in {info['seconds']:.0f} s" if info.get("seconds") else "") + "; every number and figure below",
         f"comes from that run (raw numbers: [`{rel}/raw.csv`]({rel}/raw.csv), [`{rel}/per_frame.csv`]({rel}/per_frame.csv)).",
         "Render time excludes export and BVH build, which are listed apart (per frame, medians):"
         + "".join(f" {sc}: export {r.get('export_seconds', 0):.4f} s, BVH {r.get('bvh_seconds', 0):.4f} s;"
                   for sc, r in info["references"].items())
         + " Cycles' time is its `time_limit` (which excludes synchronisation).",
         "relMSE := mean((img − ref)²) / mean(ref²) over pixels and RGB; the reference is our path tracer at high spp.", "",
         "## Summary", "",
         "Efficiency ratios of equal-error times (> 1: the first is more efficient):", "",
         "| scene | ReSTIR GI / path tracing | Cycles / path tracing | ReSTIR GI / Cycles |", "|---|---|---|---|"]
    for sc, s in info["summary"].items():
        L.append(f"| {sc} | {s['restir_over_pt']:.2f}× | {s.get('cycles_over_pt', float('nan')):.2f}× | "
                 f"{s.get('restir_over_cycles', float('nan')):.2f}× |")
    L += ["", "## References (the correctness check)", "",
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
    for sc, s in info["summary"].items():
        line = (f"- **{sc}**: {s['restir_seconds']:.3f} s of ReSTIR GI (relMSE {s['restir_relmse']:.4f}) is worth "
                f"{s['restir_over_pt']:.2f}× its time in our path tracing.")
        if "cycles_over_pt" in s:
            line += (f" Cycles in {s['cycles_seconds']:.3f} s reaches relMSE {s['cycles_relmse']:.4f} "
                     f"(Cycles / path tracing {s['cycles_over_pt']:.2f}×; ReSTIR GI / Cycles {s['restir_over_cycles']:.2f}×).")
        L.append(line)
    L += ["", "## Error per frame of the animation", "", f"![error per frame]({rel}/error_per_frame.png)", "",
          "## Crops and FLIP maps", ""]
    for sc in info["references"]:
        L.append(f"![{sc}]({rel}/crops_{sc}.png)")
    L += ["", "## Time per stage", "", f"![stage times]({rel}/stage_times.png)", "", "## Effects plan", ""]
    with open(os.path.join(out, "effects.md")) as f:
        L.append(f.read())
    with open(doc_path, "w") as f:
        f.write("\n".join(L) + "\n")
