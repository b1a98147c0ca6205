"""The README's figures are the ones in the committed files the commands wrote (docs/benchmark.json
from build.py benchmark, docs/study/study.json from build.py study), so the front page cannot drift
from the measurements."""
import json
import os
import re

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
README = open(os.path.join(ROOT, "README.md")).read()
ROWS = {"sun room": "sun_room", "Cornell box": "cornell_box", "animation": "animation", "features": "features",
        "many lights": "many_lights"}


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
        di_over_cycles = s["restir_di_over_pt"] / s["cycles_over_pt"]
        assert cells[1:] == [f"{s['restir_over_cycles']:.2f}×", f"{di_over_cycles:.2f}×", f"{s['restir_over_pt']:.2f}×",
                             f"{s['restir_di_over_pt']:.2f}×", f"{s['restir_equal_sample']:.2f}×"], (label, cells)
    checks = [r["relmse_reference_vs_cycles"] for r in study["references"].values()]
    assert f"relMSE {min(checks):.5f}–{max(checks):.5f}" in README
    assert f"`{study['command']}`" in README


def test_the_one_spatial_pass_figures_are_those_of_docs_study():
    """The README's comparison of the default (2 spatial passes) with the old default, 1."""
    import csv
    with open(os.path.join(ROOT, "docs", "study", "equal_time.csv")) as f:
        rows = {(r["scene"], r["method"]): r for r in csv.DictReader(f)}
    study = load("docs", "study", "study.json")
    text = " ".join(README.split())
    names = {"sun_room": "the sun room", "animation": "the animation", "cornell_box": "the Cornell box",
             "many_lights": "many lights", "features": "features"}
    for scene, name in names.items():
        one = float(rows[(scene, "ReSTIR GI 1 spatial pass")]["speedup_over_pt"])
        two = study["summary"][scene]["restir_over_pt"]
        phrase = f"{one:.2f}× on {name} (2 passes: {two:.2f}×)" if scene == "sun_room" else f"{one:.2f}× on {name} ({two:.2f}×)"
        assert phrase in text, phrase


def test_the_speed_figures_are_those_of_docs_benchmark():
    bench = load("docs", "benchmark.json")
    speed = [line for line in README.splitlines() if line.startswith("| ReSTIR GI frame, 640×360")]
    assert len(speed) == 1 and speed[0].endswith(f"| {bench['speed']['median_frame_seconds']:.2f} s |")
    assert row("the same with 1 direct-light path").endswith(f"| {bench['speed_direct_1']['median_frame_seconds']:.2f} s |")
    et = bench["equal_time"]
    assert row("equal time, 160×90").endswith(f"| {et['median_restir_relmse']:.4f} |")
    assert row("path tracing given at least").endswith(f"| {et['median_pt_relmse']:.4f} |")
    assert f"`{bench['command']}`" in README


def test_the_per_sample_figures_are_those_of_docs_benchmark_per_sample():
    bench = load("docs", "benchmark_per_sample.json")
    for scene, r in bench["per_sample"]["scenes"].items():
        cells = [c.strip() for c in row(f"per sample: {scene}").strip("|").split("|")]
        assert cells[1:] == [f"{r['ours_relmse']:.4f}", f"{r['cycles_relmse']:.4f}", f"{r['error_ratio']:.2f}",
                             f"{r['ours_samples_per_second_160x90'] / 1e3:.0f} k", f"{r['cycles_samples_per_second_160x90'] / 1e3:.0f} k",
                             f"{r['speed_ratio']:.2f}"], (scene, cells)
    assert f"`{bench['command']}`" in README


def test_the_check_sees_a_stale_figure():
    """Negative control: the check's formatting finds a figure that is off by 0.01."""
    s = load("docs", "study", "study.json")["summary"]["sun_room"]
    assert f"{s['restir_over_cycles'] + 0.01:.2f}×" not in row("sun room")


def test_every_picture_and_link_in_the_readme_exists():
    for target in re.findall(r"\]\(([^)#]+)\)", README):
        if not target.startswith("http"):
            assert os.path.exists(os.path.join(ROOT, target)), target


def test_the_direct_light_reuse_speed_is_that_of_docs_benchmark_speed_di():
    bench = load("docs", "benchmark_speed_di.json")
    assert bench["speed"]["settings"]["restir_di"] and bench["speed"]["settings"]["restir_direct_samples"] == 1
    assert f"**{bench['speed']['median_frame_seconds']:.2f} s**" in README
    assert f"alone {bench['speed']['median_stage_seconds']['restir_di']:.2f} s" in README
    assert f"`{bench['command']}`" in README


def test_the_scale_figures_are_those_of_docs_benchmark_scale():
    ls = load("docs", "benchmark_scale.json")["large_scene"]
    assert row(f"1M triangles: frame-1 overhead, median of {ls['repeats']} runs").endswith(
        f"| {ls['frame_1_overhead_seconds']:.2f} s |")
    assert row("1M triangles: overhead of the frames").endswith(f"| {ls['median_later_overhead_seconds']:.2f} s |")
    assert row("1M triangles: the same, worst frame").endswith(f"| {ls['worst_later_overhead_seconds']:.2f} s |")
    assert row("1M triangles: peak resident").endswith(f"| {ls['peak_rss_gb']:.2f} GB |")
    assert row("1M triangles: resident memory before").endswith(f"| {ls['rss_before_first_frame_gb']:.2f} GB |")
    assert f"`{load('docs', 'benchmark_scale.json')['command']}`" in README
    per_tri = (ls["peak_rss_gb"] - ls["rss_before_first_frame_gb"]) * 1e3 / (ls["triangles"] / 1e6)
    assert f"about {per_tri:.0f} bytes per triangle" in README


def test_the_ten_million_triangle_figures_are_those_of_docs_benchmark_scale_10m():
    b = load("docs", "benchmark_scale_10m.json")
    ls = b["large_scene"]
    assert row("10M triangles: frame-1 overhead").endswith(f"| {ls['frame_1_overhead_seconds']:.2f} s |")
    assert row("10M triangles: overhead of the frames").endswith(f"| {ls['median_later_overhead_seconds']:.2f} s |")
    assert row("10M triangles: peak resident").endswith(f"| {ls['peak_rss_gb']:.2f} GB |")
    assert f"`{b['command']}`" in README


def test_the_hard_case_count_is_that_of_the_registry():
    import sys
    sys.path.insert(0, os.path.join(ROOT, "tests"))
    from hard_cases import CASES
    assert f"{len(CASES)} named cases" in README


def test_the_farm_boundary_table_is_that_of_docs_farm_boundaries():
    from addon.devtools.farm_quality import table
    result = load("docs", "farm_boundaries.json")
    assert table(result) in README
    assert f"`{result['command']}`" in README
