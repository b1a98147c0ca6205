"""``python3 build.py study --quick`` writes the plot, tables and CSV, with finite numbers."""
import csv
import json
import math
import os
import subprocess
import sys

import pytest

pytestmark = [pytest.mark.bpy, pytest.mark.slow]

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_quick_study(tmp_path):
    out = tmp_path / "study"
    r = subprocess.run([sys.executable, os.path.join(ROOT, "build.py"), "study", "--quick", "--out", str(out)],
                       cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    for f in ("error_vs_time.png", "error_per_frame.png", "stage_times.png", "equal_time.md", "equal_time.csv",
              "raw.csv", "per_frame.csv", "effects.md", "crops_cornell_box.png", "crops_animation.png"):
        assert (out / f).stat().st_size > 0, f
    with open(out / "raw.csv") as fh:
        rows = list(csv.DictReader(fh))
    methods = {r["method"] for r in rows}
    assert {"Path tracing", "ReSTIR GI", "ReSTIR GI biased", "Cycles (equal time)", "ReSTIR DI + GI", "ReSTIR DI only",
            "ReSTIR GI initial only", "ReSTIR GI + OIDN", "Cycles + OIDN (equal time)"} <= methods
    for row in rows:
        for k in ("seconds", "relmse", "relmse_per_pixel", "flip", "bias2", "variance", "efficiency", "denoise_seconds"):
            assert math.isfinite(float(row[k])) and float(row[k]) >= 0, (k, row)
        # The denoised rows count OIDN's time in their seconds; no other row runs it.
        assert (float(row["denoise_seconds"]) > 0) == ("OIDN" in row["method"]), row
        assert float(row["seconds"]) >= float(row["denoise_seconds"]), row
    with open(out / "equal_time.csv") as fh:
        eq = list(csv.DictReader(fh))
    assert all(math.isfinite(float(r["speedup_over_pt"])) for r in eq)
    # The equal-sample ratio against 1-spp path tracing: finite and positive for every ReSTIR row with
    # one chain and no denoiser, absent for the others.
    for e in eq:
        one_chain = e["method"].startswith("ReSTIR") and e["chains"] == "1" and "OIDN" not in e["method"]
        assert math.isfinite(float(e["equal_sample_vs_pt1"])) == one_chain, e
        if one_chain:
            assert float(e["equal_sample_vs_pt1"]) > 0, e
    with open(out / "equal_time.md") as fh:
        table = fh.read()
    assert "relMSE(PT 1 spp) / relMSE" in table and "| ReSTIR DI + GI (frame 4) |" in table
    study = json.loads((out / "study.json").read_text())
    for scene in ("cornell_box", "animation"):
        s = study["summary"][scene]
        for k in ("restir_over_pt", "restir_over_cycles", "restir_equal_sample", "restir_di_equal_sample",
                  "restir_di_over_pt", "restir_oidn_relmse", "cycles_oidn_relmse"):
            assert math.isfinite(s[k]) and s[k] > 0, (scene, k, s)
        # Cycles' own denoiser and the compositor's Denoise node are the same filter on the same inputs.
        assert study["references"][scene]["relmse_cycles_oidn_vs_compositor_oidn"] < 1e-6
    report = (out / "accuracy_vs_time.md").read_text()
    assert "equal samples: ReSTIR DI + GI" in report and "relMSE Cycles + OIDN" in report
    assert "relMSE(our reference, Cycles reference)" in r.stdout
    effects = (out / "effects.md").read_text()
    assert "True" in effects and "False" not in effects    # forcing every effect on kept the image
