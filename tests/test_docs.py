"""The README's figures are the ones in the committed files the commands wrote (docs/benchmark.json
from build.py benchmark, docs/study/study.json from build.py study), so the front page cannot drift
from the measurements."""
import json
import os
import re

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
README = open(os.path.join(ROOT, "README.md")).read()
ROWS = {"sun room": "sun_room", "Cornell box": "cornell_box", "animation": "animation"}


def load(*path):
    with open(os.path.join(ROOT, *path)) as f:
        return json.load(f)


def row(label: str) -> str:
    """The README table row that starts with `label`."""
    found = [line for line in README.splitlines() if line.startswith(f"| {label}")]
    assert len(found) == 1, (label, found)
    return found[0]


def test_the_study_figures_are_those_of_docs_study():
    study = load("docs", "study", "study.json")
    for label, scene in ROWS.items():
        s = study["summary"][scene]
        cells = [c.strip() for c in row(label).strip("|").split("|")]
        assert cells[1:] == [f"{s['restir_over_cycles']:.2f}×", f"{s['restir_over_pt']:.2f}×"], (label, cells)
    checks = [r["relmse_reference_vs_cycles"] for r in study["references"].values()]
    assert f"relMSE {min(checks):.5f}–{max(checks):.5f}" in README
    assert f"`{study['command']}`" in README


def test_the_speed_figures_are_those_of_docs_benchmark():
    bench = load("docs", "benchmark.json")
    speed = [line for line in README.splitlines() if line.startswith("| ReSTIR GI frame, 640×360")]
    assert len(speed) == 1 and speed[0].endswith(f"| {bench['speed']['median_frame_seconds']:.2f} s |")
    assert row("the same with 1 direct-light path").endswith(f"| {bench['speed_direct_1']['median_frame_seconds']:.2f} s |")
    et = bench["equal_time"]
    assert row("equal time, 160×90").endswith(f"| {et['median_restir_relmse']:.4f} |")
    assert row("path tracing given at least").endswith(f"| {et['median_pt_relmse']:.4f} |")
    assert f"`{bench['command']}`" in README


def test_the_direct_light_reuse_figures_are_those_of_docs_benchmark_di():
    base = {"Cornell box": load("docs", "benchmark_di", "cornell_box.json"), "animation": load("docs", "benchmark.json"),
            "light types": load("docs", "benchmark_di", "light_types.json"),
            "many lights": load("docs", "benchmark_di", "many_lights.json")}
    di = {"Cornell box": load("docs", "benchmark_di", "cornell_box_di.json"),
          "animation": load("docs", "benchmark_di", "animation_di.json"),
          "light types": load("docs", "benchmark_di", "light_types_di.json"),
          "many lights": load("docs", "benchmark_di", "many_lights_di.json")}
    for label in base:
        cells = [c.strip() for c in row(f"DI: {label}").strip("|").split("|")]
        a, b = base[label]["equal_time"], di[label]["equal_time"]
        assert b["restir_di"] and not a.get("restir_di", False)
        assert cells[1:] == [f"{x:.4f}" for x in (a["median_restir_relmse"], a["median_pt_relmse"],
                                                   b["median_restir_relmse"], b["median_pt_relmse"])], (label, cells)


def test_the_check_sees_a_stale_figure():
    """Negative control: the check's formatting finds a figure that is off by 0.01."""
    s = load("docs", "study", "study.json")["summary"]["sun_room"]
    assert f"{s['restir_over_cycles'] + 0.01:.2f}×" not in row("sun room")


def test_every_picture_and_link_in_the_readme_exists():
    for target in re.findall(r"\]\(([^)#]+)\)", README):
        if not target.startswith("http"):
            assert os.path.exists(os.path.join(ROOT, target)), target
