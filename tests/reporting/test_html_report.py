"""`evaluate --render` and `align2act report`: report.md, traces beside the results, and an HTML report that a
headless Chromium renders (tables, plots, animations). Skips the browser part where /usr/bin/chromium is absent
(Debian's `chromium` package)."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from align2act.cli import main
from align2act.scenario_io import save_scenario
from tests.builders import red_light_scenario, straight_lead_scenario

pytestmark = pytest.mark.slow
CHROMIUM = Path("/usr/bin/chromium")


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    """A finished `evaluate --render` of two short scenarios (a red light, a stopped lead car) x two planners."""
    root = tmp_path_factory.mktemp("report")
    folder = root / "scenarios"
    folder.mkdir()
    save_scenario(red_light_scenario(num_iterations=30), folder / "a_red")
    save_scenario(straight_lead_scenario(lead_gap=25.0, num_iterations=30), folder / "b_lead")
    out = root / "eval"
    rc = main(["evaluate", "--scenarios", str(folder), "--planners", "rules", "align2act:no_llm", "--workers", "1",
               "--out", str(out), "--render"])
    assert rc == 0
    return out


def test_evaluate_writes_report_md_summary_extras_and_traces(rendered):
    md = (rendered / "report.md").read_text()
    assert "## Table 1: scores (x100)" in md and "| rules | - |" in md and "## Latency per stage" in md
    assert "## Safety and the pipeline's counters" in md and "## Shield level per step" in md
    summary = json.loads((rendered / "summary.json").read_text())
    lat = summary["latency_ms"]["align2act:no_llm|nonreactive"]
    assert {"shield", "mpc", "step"} <= set(lat) and lat["step"]["count"] == 2 * 29
    assert summary["faithfulness"] == {}  # no LLM in these planners
    results = sorted(p for p in (rendered / "runs").rglob("*.json") if not p.name.endswith(".trace.json"))
    traces = sorted((rendered / "runs").rglob("*.trace.json"))
    assert len(results) == 4 and [t.name.replace(".trace", "") for t in traces] == [r.name for r in results]
    for r in results:
        row = json.loads(r.read_text())
        assert "trace" not in row and row["red_light_violations"] == [] and "keep_trace" not in row["settings"]
    trace = json.loads(traces[0].read_text())
    assert trace["frames"][0]["i"] == 0 and trace["frames"][-1]["i"] == 29


def test_a_rerun_with_render_resumes_and_one_without_keeps_the_traces(rendered, capsys):
    args = ["evaluate", "--scenarios", str(rendered.parent / "scenarios"), "--planners", "rules", "align2act:no_llm",
            "--workers", "1", "--out", str(rendered)]
    assert main([*args, "--render"]) == 0
    assert "0 job(s) run, 4 resumed" in capsys.readouterr().out
    assert main(args) == 0  # the trace does not enter the settings: nothing to run again
    assert "0 job(s) run, 4 resumed" in capsys.readouterr().out


def test_html_pages_link_their_plots_and_animations(rendered):
    report = rendered / "report"
    index = (report / "index.html").read_text()
    for src in re.findall(r'<img[^>]* src="([^"]+)"', index):
        assert (report / src).is_file(), src
    pages = sorted((report / "scenarios").glob("*.html"))
    assert len(pages) == 2 and all(f'href="scenarios/{p.name}"' in index for p in pages)
    page = pages[0].read_text()
    gifs = re.findall(r'<img[^>]* src="([^"]+\.gif)"', page)
    assert len(gifs) == 2  # one per planner
    with Image.open(pages[0].parent / gifs[0]) as gif:
        assert gif.n_frames == 11  # iterations 0, 3, ..., 27 and the last, 29


def _chromium(*args: str, profile: Path) -> subprocess.CompletedProcess:
    cmd = [str(CHROMIUM), "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
           "--disable-component-update", "--disable-sync", "--no-first-run", f"--user-data-dir={profile}",
           "--virtual-time-budget=10000", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)


def _colour_pixels(png: Path, rgb: tuple[int, int, int], tol: int = 12) -> int:
    a = np.asarray(Image.open(png).convert("RGB")).astype(int)
    return int(np.sum(np.all(np.abs(a - np.array(rgb)) <= tol, axis=-1)))


@pytest.mark.skipif(not CHROMIUM.is_file(), reason="no /usr/bin/chromium (Debian package `chromium`)")
def test_chromium_renders_the_tables_plots_and_animation(rendered, tmp_path):
    report = rendered / "report"
    index_url = (report / "index.html").resolve().as_uri()
    shot = tmp_path / "index.png"
    res = _chromium(f"--screenshot={shot}", "--window-size=1300,2200", index_url, profile=tmp_path / "p1")
    assert shot.is_file(), res.stderr[-2000:]
    pixels = np.asarray(Image.open(shot).convert("L"))
    assert pixels.shape == (2200, 1300) and np.mean(pixels < 240) > 0.02  # not a blank page
    assert _colour_pixels(shot, (0x4C, 0x72, 0xB0)) > 200  # the first planner's bars in the score plot
    assert _colour_pixels(shot, (0xEE, 0xF1, 0xF6)) > 500  # table header cells
    dom = _chromium("--dump-dom", index_url, profile=tmp_path / "p2").stdout
    assert dom.count("<table>") >= 5 and "Table 1: scores (x100)" in dom
    loaded = re.findall(r'<img[^>]*data-loaded="(\d+)"', dom)
    assert len(loaded) == len(re.findall(r"<img", dom)) >= 3 and all(int(w) > 100 for w in loaded)

    page = sorted((report / "scenarios").glob("*.html"))[0]
    shot2 = tmp_path / "scenario.png"
    _chromium(f"--screenshot={shot2}", "--window-size=1300,1400", page.resolve().as_uri(), profile=tmp_path / "p3")
    assert _colour_pixels(shot2, (0xE3, 0x77, 0xC2)) > 50  # the ego in the animation's first frame
    dom2 = _chromium("--dump-dom", page.resolve().as_uri(), profile=tmp_path / "p4").stdout
    assert re.findall(r'<img[^>]*data-loaded="(\d+)"', dom2) == ["480", "480"]


def test_report_command_rebuilds_from_the_store_alone(rendered, tmp_path, capsys):
    # an interrupted evaluation: only runs/ is there (no results.jsonl, no summary.json)
    partial = tmp_path / "partial"
    shutil.copytree(rendered / "runs", partial / "runs")
    assert main(["report", str(partial), "--animate"]) == 0  # `--animate` alone: draw no animation
    assert "report/index.html" in capsys.readouterr().out
    md = (partial / "report.md").read_text()
    assert re.search(r"\| rules \| - \| \d+\.\d\d \| - \| 2 \|", md)  # CLS-NR only, over both scenarios
    page = next((partial / "report" / "scenarios").glob("*.html")).read_text()
    assert "not animated" in page and not list((partial / "report" / "media").glob("*.gif"))
    assert main(["report", str(tmp_path / "nothing")]) != 0
    assert "No such evaluation folder" in capsys.readouterr().err
