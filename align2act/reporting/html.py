"""The static HTML report (no server: open OUT/report/index.html in a browser).

index.html: the run's facts, every table of report.md, the plots (score per type per planner, latency per
stage, shield levels) and a list of the scenarios; scenarios/<id>.html: per scenario, each planner and mode
that ran it with its score, terms and violations, the animation of its trace (when the evaluation kept one:
`evaluate --render`), and beside it the chain text of every LLM call with its claims checked against the scene.
"""

from __future__ import annotations

import html
import json
import os
from pathlib import Path

from ..atomic import write_atomic
from ..evaluation.jobs import Job, safe_name
from ..evaluation.store import ResultStore
from . import tables
from .traces import load_trace

CSS = """
body { font-family: system-ui, sans-serif; margin: 1.5em; color: #222; max-width: 1400px; }
table { border-collapse: collapse; margin: 0.6em 0 0.2em; font-size: 13px; }
th, td { border: 1px solid #bbb; padding: 3px 7px; text-align: right; }
th { background: #eef1f6; } td:first-child, th:first-child { text-align: left; }
p.note { font-size: 12px; color: #555; max-width: 1100px; }
img.plot { max-width: 100%; border: 1px solid #ddd; margin: 0.3em 0.6em 0.3em 0; }
.job { display: flex; gap: 1.2em; align-items: flex-start; border-top: 2px solid #ccd; padding-top: 0.6em; }
.job > .media { flex: 0 0 490px; } .media p.note { max-width: 480px; }
.calls { max-height: 640px; overflow-y: auto; font-size: 12px; flex: 1 1 400px; min-width: 300px; }
.calls pre { background: #f6f6f6; padding: 4px 6px; white-space: pre-wrap; margin: 2px 0 8px; }
.bad { color: #b00020; } .ok { color: #1b7f3b; }
"""


def _table_html(t: tables.Table) -> str:
    head = "".join(f"<th>{html.escape(c)}</th>" for c in t.columns)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in row) + "</tr>" for row in t.rows)
    note = f'<p class="note">{html.escape(t.note)}</p>' if t.note else ""
    return f"<h2>{html.escape(t.title)}</h2>\n<table><tr>{head}</tr>{body}</table>{note}\n"


# Marks each image with its decoded width once the page has loaded (0: broken): a headless browser's DOM dump
# then tells whether the pictures rendered (tests/reporting), and a reader's devtools show a broken link.
LOAD_PROBE = ("<script>window.addEventListener('load', () => document.querySelectorAll('img').forEach("
              "i => i.setAttribute('data-loaded', i.complete ? i.naturalWidth : 0)));</script>")


def _page(title: str, body: str) -> str:
    return (f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>'
            f"<style>{CSS}</style></head><body>\n{body}\n{LOAD_PROBE}\n</body></html>\n")


def scenario_page_name(scenario: str) -> str:
    return f"{safe_name(scenario)}.html"


def _verification_html(ver: dict | None, parsed: bool = True) -> str:
    if not parsed:
        return '<div class="bad">the answer did not parse: no claims to check</div>'
    if ver is None:
        return "<div>not checked (the proposer gave no prompt to check the claims against)</div>"
    items = []
    for c in [*(ver.get("checks") or []), *([ver["action"]] if ver.get("action") else [])]:
        cls = "ok" if c["ok"] else "bad"
        items.append(f'<span class="{cls}">{html.escape(c["field"])}: {html.escape(c["claimed"])}'
                     f'{"" if c["ok"] else " (scene: " + html.escape(c["actual"]) + ")"}</span>')
    claimed, actual = set(ver.get("hazards_claimed") or []), set(ver.get("hazards_actual") or [])
    items.append(f"hazards named {sorted(claimed) or '-'}, found by the shield's check {sorted(actual) or '-'}")
    if ver.get("unsupported"):
        items.append('<span class="bad">caution without a verified reason</span>')
    return "<br>".join(items)


def _fold_trajectory(chain: str) -> str:
    """The chain with its trajectory lines on one line (16 short number pairs would fill the column)."""
    lines = chain.splitlines()
    for k, line in enumerate(lines):
        if line.startswith("Trajectory"):
            return "\n".join([*lines[: k + 1], " | ".join(lines[k + 1:])])
    return chain


def _calls_html(calls: list[dict]) -> str:
    if not calls:
        return "<p>no LLM call in this run</p>"
    out = []
    for c in calls:
        ex = c.get("action_executed")
        ex_html = "" if ex is None else (
            f'<br><span class="{"ok" if ex["ok"] else "bad"}">executed plan: {html.escape(ex["actual"])} '
            f'(action {html.escape(ex["claimed"])})</span>')
        shield = f"<br>shield: {html.escape(c['shield_step'])}" if c.get("shield_step") else ""
        sel = f"; executed candidate: {html.escape(str(c['selected']))}" if c.get("selected") else ""
        out.append(f"<div><b>t = {c['time_s']:.1f} s</b> (step {c['iteration']}{sel})"
                   f"<pre>{html.escape(_fold_trajectory(c['chain']))}</pre>"
                   f"{_verification_html(c.get('verification'), c.get('parsed', True))}{ex_html}"
                   f"{shield}</div>")
    return "\n".join(out)


def _job_summary(row: dict) -> str:
    if "skipped" in row:
        return f"<p>not scored: {html.escape(row['skipped'])}</p>"
    terms = ", ".join(f"{k} {v:.2f}" if isinstance(v, (int, float)) else f"{k} -"
                      for k, v in (row.get("terms") or {}).items())
    red = len(row.get("red_light_violations") or [])
    col = tables._at_fault(row)  # noqa: SLF001
    fails = row.get("failures", 0)
    return (f"<p>score <b>{100.0 * (row.get('score') or 0.0):.1f}</b> ({html.escape(str(row.get('score_name')))}); "
            f"at-fault collisions {col}; red-light violations {red}; planner failures {fails}<br>"
            f'<span class="note">{html.escape(terms)}</span></p>')


def _write_scenario_page(folder: Path, scenario_id: str, rows: list[dict], store: ResultStore,
                         animate_specs: set[str] | None) -> Path:
    from ..scenarios.registry import get_scenario

    scenario = None
    sections = [f'<p><a href="../index.html">&larr; report</a></p><h1>{html.escape(scenario_id)}</h1>']
    for row in rows:
        job = Job(row["planner"], row["scenario"], row["mode"])
        head = f"<h2>{html.escape(row['planner'])} &middot; {html.escape(row['mode'])}</h2>" + _job_summary(row)
        trace = load_trace(store.path(job)) if "skipped" not in row else None
        if trace is None:
            sections.append(head + "<p>no trace stored: run <code>align2act evaluate ... --render</code> for an "
                                   "animation of this run</p>")
            continue
        gif_rel = f"media/{safe_name(scenario_id)}--{safe_name(row['planner'])}--{row['mode']}.gif"
        gif = folder / gif_rel
        wanted = animate_specs is None or row["planner"] in animate_specs
        if wanted and (not gif.is_file() or gif.stat().st_mtime < _mtime(store.path(job))):
            from .animate import animate

            scenario = scenario or get_scenario(scenario_id)
            animate(scenario, trace, gif, title=f"{row['planner']} ({row['mode']})")
        media = (f'<img class="anim" src="../{html.escape(gif_rel)}" width="480" alt="animation of '
                 f'{html.escape(row["planner"])} in {html.escape(scenario_id)}">' if gif.is_file() else
                 "<p>(not animated: see <code>align2act report --animate</code>)</p>")
        legend = ("<p class=\"note\">blue dashed: the LLM's proposal; orange: after the shield; green: the executed "
                  "plan; red edge: a hazard the LLM named; violet edge: a hazard the shield's check finds that the "
                  "LLM did not name; stop lines in their light's colour.</p>")
        calls = _calls_html(trace.get("calls") or [])
        sections.append(head + f'<div class="job"><div class="media">{media}{legend}</div>'
                               f'<div class="calls"><h3>LLM calls</h3>{calls}</div></div>')
    path = folder / "scenarios" / scenario_page_name(scenario_id)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, _page(scenario_id, "\n".join(sections)))
    return path


def _mtime(path: Path) -> float:
    try:
        return os.stat(path).st_mtime
    except OSError:
        return 0.0


def write_report(out: str | Path, run: tables.Run, animate_specs: list[str] | None = None,
                 folder: str | Path | None = None) -> Path:
    """Write the HTML report of the evaluation in `out` (default folder: OUT/report); returns index.html.
    `animate_specs`: the planners whose traces are animated (default: every trace)."""
    from . import plots

    out = Path(out)
    folder = Path(folder) if folder is not None else out / "report"
    folder.mkdir(parents=True, exist_ok=True)
    store = ResultStore(out)
    images = []
    for mode, label in tables.MODE_COLUMNS:
        if mode in run.modes and plots.score_per_type(run, mode, folder / "media" / f"score_per_type_{mode}.png"):
            images.append((f"media/score_per_type_{mode}.png", f"score per scenario type, {label}"))
    if plots.latency_per_stage(run, folder / "media" / "latency_per_stage.png"):
        images.append(("media/latency_per_stage.png", "latency per stage"))
    if plots.fallback_levels(run, folder / "media" / "shield_levels.png"):
        images.append(("media/shield_levels.png", "shield level per step"))
    specs = None if animate_specs is None else set(animate_specs)
    by_scenario: dict[str, list[dict]] = {}
    for r in run.rows:
        by_scenario.setdefault(r["scenario"], []).append(r)
    links = []
    for sid, rows in by_scenario.items():
        _write_scenario_page(folder, sid, rows, store, specs)
        scores = ", ".join(f"{r['planner']} {r['mode']} {100.0 * r['score']:.0f}" for r in rows
                           if r.get("score") is not None)
        links.append(f'<li><a href="scenarios/{html.escape(scenario_page_name(sid))}">{html.escape(sid)}</a> '
                     f'<span class="note">{html.escape(scores)}</span></li>')
    r = run.info.get("run") or {}
    facts = (f"{len(by_scenario)} scenario(s); planners: {', '.join(run.planners)}; modes: {', '.join(run.modes)}"
             + (f"; {r.get('jobs')} job(s), wall {r.get('wall_s', 0.0):.0f} s" if r else ""))
    body = [f"<h1>Evaluation report</h1><p>{html.escape(facts)}</p>"]
    body += [_table_html(t) for t in tables.all_tables(run)]
    body.append("<h2>Plots</h2>" + "".join(f'<img class="plot" src="{html.escape(src)}" alt="{html.escape(alt)}">'
                                           for src, alt in images))
    body.append(f"<h2>Scenarios</h2><ul>{''.join(links)}</ul>")
    index = folder / "index.html"
    write_atomic(index, _page("Evaluation report", "\n".join(body)))
    write_atomic(folder / "report.json", json.dumps({"images": [s for s, _ in images],
                                                     "scenarios": list(by_scenario)}, indent=1) + "\n")
    return index
