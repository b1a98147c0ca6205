"""``python3 build.py study --quick`` writes the plot, tables and CSV, with finite numbers."""
import csv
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
    assert {"Path tracing", "ReSTIR GI", "ReSTIR GI biased", "Cycles (equal time)"} <= methods
    for row in rows:
        for k in ("seconds", "relmse", "relmse_per_pixel", "flip", "bias2", "variance", "efficiency"):
            assert math.isfinite(float(row[k])) and float(row[k]) >= 0, (k, row)
    with open(out / "equal_time.csv") as fh:
        eq = list(csv.DictReader(fh))
    assert all(math.isfinite(float(r["speedup_over_pt"])) for r in eq)
    assert "relMSE(our reference, Cycles reference)" in r.stdout
    effects = (out / "effects.md").read_text()
    assert "True" in effects and "False" not in effects    # forcing every effect on kept the image
