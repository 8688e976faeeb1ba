"""Fidelity, measured: one nuPlan `run_simulation` output against our simulator, per scenario and per CLS term.

For every SimulationLog of a `run_simulation` output directory (nuPlan's loop, our scenarios through
`scenario_builder=align2act`), the same scenario runs in our simulator with the matching planner and mode, and
is scored with the code `align2act evaluate` uses (`align2act.metrics.evaluate` on the simulated history). Per
scenario: the ego position difference over the N - 1 states nuPlan simulates (it never executes the last
planner call; we simulate N: the first N - 1 are compared), the first iteration where it exceeds 1 cm, each
CLS term nuPlan (its `metrics/<term>.parquet`, `metric_score`) against ours, and the CLS both sides (nuPlan's
per-scenario aggregator `score`, ours `evaluate`'s `cls`). A third column scores nuPlan's own ego states
with our metric code (our history with its ego states swapped for nuPlan's, N - 1 states): where that agrees
with nuPlan and ours does not, the difference is the engines' states; where it does not agree, the metrics'.
A fourth scores our own first N - 1 states the same way: before `evaluate` scored nuPlan's span (our N states
then, nuPlan's N - 1; `align2act.metrics.engine.nuplan_span`), it was what `evaluate` would have given; now it
equals ours.

Targets (issue 13, section 3): ego states within 1 cm over the whole run, every CLS term within 1e-2 per
scenario, the aggregated CLS within 0.001 (0.1 on the x100 scale).

Run in a venv with nuplan-devkit (the run's planner and scenario classes are unpickled from its logs):

    PYTHONPATH=. NUPLAN_SIMULATION_ALLOW_ANY_BUILDER=1 nice -n 19 python benchmarks/nuplan_fidelity.py \\
        /work/pdm_runs/closed_loop_nonreactive_agents/rules_nr --planner rules --out /work/fidelity/rules_nr

Writes `rows.jsonl` (one row per scenario), `rows.csv` (the flat columns) and `summary.txt` to --out.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import glob
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

TERMS = ("no_ego_at_fault_collisions", "drivable_area_compliance", "ego_is_making_progress",
         "driving_direction_compliance", "ego_progress_along_expert_route", "time_to_collision_within_bound",
         "speed_limit_compliance", "ego_is_comfortable")
STATE_TOL_M = 0.01
TERM_TOL = 1e-2
AGG_TOL = 1e-3  # on the 0..1 scale (0.1 on the x100 scale)
MODES = {"closed_loop_nonreactive_agents": "nonreactive", "closed_loop_reactive_agents": "reactive"}


def scenario_id(token: str) -> str:
    """Our scenario id of a built-in scenario's token (`builtin-<type>-<seed>` -> `builtin/<type>/<seed>`);
    other tokens are returned as they are."""
    if token.startswith("builtin-") and token.count("-") >= 2:
        kind, seed = token[len("builtin-"):].rsplit("-", 1)
        return f"builtin/{kind}/{seed}"
    return token


def mode_of(run_dir: Path) -> str | None:
    """The mode a run_simulation output directory was made in, from its challenge folder name."""
    for part in reversed(Path(run_dir).resolve().parts):
        if part in MODES:
            return MODES[part]
    return None


def nuplan_scores(run_dir: Path) -> tuple[dict[str, dict], dict]:
    """nuPlan's per-scenario CLS terms (`metrics/<term>.parquet`, `metric_score`) and score (the aggregator's
    per-scenario rows, `score`), keyed by scenario name; and the aggregator's final_score row."""
    import pandas as pd

    per: dict[str, dict] = {}
    for term in TERMS:
        df = pd.read_parquet(Path(run_dir) / "metrics" / f"{term}.parquet")
        for name, score in zip(df["scenario_name"], df["metric_score"], strict=True):
            per.setdefault(name, {})[term] = float(score)
    files = sorted(glob.glob(str(Path(run_dir) / "aggregator_metric" / "*.parquet")))
    if not files:
        raise FileNotFoundError(f"{run_dir}/aggregator_metric: no parquet (run_metric and the aggregator callback?)")
    agg = pd.read_parquet(files[-1])
    final = agg[agg["scenario"] == "final_score"].iloc[0].to_dict()
    for _, row in agg[(agg["scenario"] != "final_score") & agg["log_name"].notna()].iterrows():
        per.setdefault(row["scenario"], {})["cls"] = float(row["score"])
    return per, final


def simulation_logs(run_dir: Path) -> list[Path]:
    return sorted(Path(p) for p in glob.glob(str(Path(run_dir) / "simulation_log" / "**" / "*.msgpack.xz"),
                                             recursive=True))


def load_log(path: Path):
    """(scenario token, nuPlan's ego states (N - 1, 11) EgoIndex at the rear axle, the scenario nuPlan ran)."""
    from nuplan.planning.simulation.simulation_log import SimulationLog

    from align2act.importers.nuplan import ego_state_row

    log = SimulationLog.load_data(path)
    ego = np.array([ego_state_row(s.ego_state) for s in log.simulation_history.data])
    return log.scenario.token, ego, getattr(log.scenario, "scenario", None)


def same_scenario(a, b) -> bool:
    """Whether two of our Scenarios carry the same expert, agents, lights and route (the run's pickled
    scenario against the one our registry generates now)."""
    if a is None or b is None:
        return False
    pairs = [(a.ego_states, b.ego_states), (a.agents.states, b.agents.states), (a.agents.valid, b.agents.valid),
             (a.traffic_lights.states, b.traffic_lights.states), (a.route.centerline, b.route.centerline)]
    return (a.route.lane_ids == b.route.lane_ids and a.start_index == b.start_index
            and a.num_iterations == b.num_iterations
            and all(x.shape == y.shape and np.array_equal(x, y, equal_nan=True) for x, y in pairs))


def state_diff(ours: np.ndarray, theirs: np.ndarray, tol: float = STATE_TOL_M) -> dict:
    """Ego xy distance over the first len(theirs) states: max, the iteration of the max, the first iteration
    above `tol` (None: none), and the max heading / speed differences."""
    n = len(theirs)
    d = np.hypot(*(ours[:n, :2] - theirs[:, :2]).T)
    above = np.flatnonzero(d > tol)
    dh = np.abs((ours[:n, 2] - theirs[:, 2] + np.pi) % (2 * np.pi) - np.pi)
    dv = np.abs(ours[:n, 3] - theirs[:, 3])
    return {"max_xy_m": float(d.max()), "argmax_xy": int(d.argmax()), "first_above_1cm": int(above[0])
            if len(above) else None, "final_xy_m": float(d[-1]), "max_heading_rad": float(dh.max()),
            "max_vx_m_s": float(dv.max()), "n_compared": n, "n_ours": len(ours)}


def score_as_nuplan(history, ego: np.ndarray, scenario):
    """Our metrics (`evaluate`) on our history with its first len(ego) ego states replaced by `ego` (nuPlan's
    N - 1). `evaluate` scores exactly those, as nuPlan does (the expert over all N for progress;
    align2act.metrics.engine.nuplan_span)."""
    from align2act.metrics import evaluate

    states = history.ego_states.copy()
    states[:len(ego)] = ego
    return evaluate(dataclasses.replace(history, ego_states=states), scenario)


def compare_scenario(token: str, nuplan_ego: np.ndarray, nuplan: dict, planner: str, mode: str,
                     run_scenario=None) -> dict:
    """One row: our simulator and metrics on the scenario `token` against nuPlan's ego states and scores."""
    from align2act.evaluation.worker import make_planner
    from align2act.metrics import evaluate
    from align2act.scenarios.registry import get_scenario
    from align2act.sim.simulator import simulate

    sid = scenario_id(token)
    scenario = get_scenario(sid)
    if scenario.token != token:
        raise ValueError(f"scenario {sid}: token {scenario.token!r}, the log's is {token!r}")
    t0 = time.perf_counter()
    history = simulate(scenario, make_planner(planner, scenario), mode=mode)
    sim_s = time.perf_counter() - t0
    ours = evaluate(history, scenario)
    on_theirs = score_as_nuplan(history, nuplan_ego, scenario)
    first = ours  # our first N - 1 states scored as nuPlan scores them: what `evaluate` does (nuplan_span)
    row = {"scenario": sid, "token": token, "type": scenario.scenario_type, "planner": planner, "mode": mode,
           "scenario_as_run": run_scenario is None or same_scenario(run_scenario, scenario),
           **state_diff(history.ego_states, nuplan_ego), "planner_failures_ours": len(history.failures),
           "cls_nuplan": nuplan.get("cls"), "cls_ours": float(ours.cls),
           "cls_ours_on_nuplan_states": float(on_theirs.cls), "cls_ours_first_n1": float(first.cls),
           "sim_s": sim_s}
    for term in TERMS:
        row[f"{term}:nuplan"] = nuplan.get(term)
        row[f"{term}:ours"] = float(ours.terms[term])
        row[f"{term}:ours_on_nuplan_states"] = float(on_theirs.terms[term])
        row[f"{term}:ours_first_n1"] = float(first.terms[term])
    return row


def differing_terms(row: dict, side: str = "ours", tol: float = TERM_TOL) -> list[str]:
    return [t for t in TERMS if row[f"{t}:nuplan"] is None or abs(row[f"{t}:{side}"] - row[f"{t}:nuplan"]) > tol]


def _mean(xs) -> float:
    xs = [x for x in xs if x is not None]
    return float(np.mean(xs)) if xs else math.nan


def _f(x, digits: int = 4) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def summarize(rows: list[dict], final: dict | None = None) -> str:
    """The per-scenario table (every scenario), the per-term mismatch counts, the state-difference
    distribution and the aggregated CLS both sides (all, and without changing_lane)."""
    out = []
    p = out.append
    p("| scenario | max ego xy diff (m) | first > 1 cm | CLS nuPlan | CLS ours | CLS ours on nuPlan's states |"
      " CLS ours, first N - 1 | terms differing > 1e-2 (nuPlan / ours / ours on nuPlan's states) |")
    p("|---|---|---|---|---|---|---|---|")
    for r in rows:
        terms = "; ".join(f"{t} {_f(r[f'{t}:nuplan'], 3)} / {r[f'{t}:ours']:.3f} / "
                          f"{r[f'{t}:ours_on_nuplan_states']:.3f}"
                          for t in sorted(set(differing_terms(r)) | set(differing_terms(r, "ours_on_nuplan_states"))))
        first = "-" if r["first_above_1cm"] is None else r["first_above_1cm"]
        p(f"| `{r['scenario']}` | {r['max_xy_m']:.2e} | {first} | {_f(r['cls_nuplan'])} | {r['cls_ours']:.4f} |"
          f" {r['cls_ours_on_nuplan_states']:.4f} | {r['cls_ours_first_n1']:.4f} | {terms} |")
    d = np.array([r["max_xy_m"] for r in rows])
    p("")
    p(f"scenarios: {len(rows)}; scenario data as in the run: {sum(r['scenario_as_run'] for r in rows)}")
    p("max ego xy diff over the N - 1 states: " + ", ".join(
        f"<= {b:g} m: {int(np.sum(d <= b))}" for b in (1e-9, 1e-6, 1e-4, 1e-2, 0.1, 1.0)) +
        f", > 1 m: {int(np.sum(d > 1.0))}; median {np.median(d):.2e}, max {d.max():.3g} m")
    p("")
    p("| term | scenarios differing > 1e-2 (ours vs nuPlan) | ours on nuPlan's states vs nuPlan |"
      " ours, first N - 1 states scored as nuPlan, vs nuPlan | mean nuPlan | mean ours |")
    p("|---|---|---|---|---|---|")
    for t in (*TERMS, "cls"):
        key = (lambda side: f"cls_{side}") if t == "cls" else (lambda side, t=t: f"{t}:{side}")
        a = [r[key("nuplan")] for r in rows]
        counts = [sum(x is None or abs(x - r[key(side)]) > TERM_TOL for x, r in zip(a, rows, strict=True))
                  for side in ("ours", "ours_on_nuplan_states", "ours_first_n1")]
        p(f"| {t} | {' | '.join(map(str, counts))} | {_mean(a):.4f} | {_mean(r[key('ours')] for r in rows):.4f} |")
    p("")
    p("| aggregate CLS (0..1; x100 in brackets) | n | nuPlan | ours | ours on nuPlan's states |"
      " ours, first N - 1 scored as nuPlan | |nuPlan - ours| |")
    p("|---|---|---|---|---|---|---|")
    for label, sel in (("all", rows), ("without changing_lane", [r for r in rows if r["type"] != "changing_lane"])):
        a, b = _mean(r["cls_nuplan"] for r in sel), _mean(r["cls_ours"] for r in sel)
        c = _mean(r["cls_ours_on_nuplan_states"] for r in sel)
        e = _mean(r["cls_ours_first_n1"] for r in sel)
        ok = "within" if abs(a - b) <= AGG_TOL else "outside"
        p(f"| {label} (mean over scenarios) | {len(sel)} | {a:.4f} ({100 * a:.2f}) | {b:.4f} ({100 * b:.2f}) |"
          f" {c:.4f} ({100 * c:.2f}) | {e:.4f} ({100 * e:.2f}) | {abs(a - b):.4f} ({ok} {AGG_TOL:g}) |")
    if final is not None:
        p(f"nuPlan's aggregator final_score: {float(final['score']):.4f} (num_scenarios "
          f"{int(final['num_scenarios'])})")
    return "\n".join(out)


FLAT = ("scenario", "type", "max_xy_m", "argmax_xy", "first_above_1cm", "final_xy_m", "max_heading_rad",
        "max_vx_m_s", "n_compared", "n_ours", "scenario_as_run", "cls_nuplan", "cls_ours", "cls_ours_on_nuplan_states",
        "cls_ours_first_n1")


def write(rows: list[dict], text: str, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "rows.jsonl", "w") as f:
        for r in rows:
            f.write(json.dumps(r) + "\n")
    cols = [*FLAT, *(f"{t}:{s}" for t in TERMS for s in ("nuplan", "ours", "ours_on_nuplan_states",
                                                                 "ours_first_n1"))]
    with open(out / "rows.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    (out / "summary.txt").write_text(text + "\n")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run_dir", type=Path, help="a run_simulation output directory (simulation_log/, metrics/, "
                                               "aggregator_metric/)")
    ap.add_argument("--planner", required=True, help="our planner spec that matches the run's planner (rules, "
                                                     "log_replay, idm, align2act:no_llm, ...)")
    ap.add_argument("--mode", default=None, help="nonreactive | reactive (default: from the run's challenge folder)")
    ap.add_argument("--out", type=Path, required=True, help="where rows.jsonl, rows.csv, summary.txt go")
    ap.add_argument("--limit", type=int, default=None, help="only the first N logs (sorted by path)")
    ap.add_argument("--types", nargs="*", default=None, help="only these scenario types")
    args = ap.parse_args(argv)
    from tqdm import tqdm

    mode = args.mode or mode_of(args.run_dir)
    if mode is None:
        ap.error("--mode: not given and not found in the run directory's path")
    scores, final = nuplan_scores(args.run_dir)
    logs = simulation_logs(args.run_dir)
    if args.types:
        logs = [p for p in logs if any(f"-{t}-" in p.name for t in args.types)]
    logs = logs[:args.limit] if args.limit else logs
    rows = []
    for path in tqdm(logs, desc="scenarios", file=sys.stderr):
        token, ego, run_scenario = load_log(path)
        if token not in scores:
            raise KeyError(f"{path}: scenario {token!r} has no row in the run's metrics")
        rows.append(compare_scenario(token, ego, scores[token], args.planner, mode, run_scenario))
    text = summarize(rows, final if not args.limit and not args.types else None)
    write(rows, text, args.out)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
