"""What the evaluation worker stores per job beyond nuPlan's metrics, read off the simulation history:
red-light crossings, the shield's level per step, per-stage latency samples, the faithfulness counts of the
LLM calls and, with `trace`, a compact trace of the run for the report's animation (see `build_trace`).

Only what the planner put into Plan.info is read: a planner that reports nothing gets empty counts.
"""

from __future__ import annotations

import numpy as np

from ..pipeline.verify import check_action
from . import faithfulness
from .violations import red_light_violations

# per-stage latency samples, in the report's order; `step` is the whole planner call as the simulator timed it
STAGES = ("prompt", "llm", "parse", "adapter", "proposal", "shield", "mpc", "select", "step")
TRACE_EVERY = 3  # iterations between trace frames (0.3 s): enough for an animation, small on disk
TRACE_PLAN_EVERY = 5  # plan points kept per trace frame: every 0.5 s of the 8 s plan


def stage_samples_ms(plans) -> dict[str, list[float]]:
    """Per stage, the time (ms) of every step that ran it; prompt / LLM / parse only at LLM calls."""
    out: dict[str, list[float]] = {}
    for p in plans:
        if p is None:
            continue
        info = p.info
        stages = dict(info.get("stage_s") or {})
        stages.update(info.get("llm_stage_s") or {})
        for k, v in stages.items():
            if v is not None and np.isfinite(v):
                out.setdefault(k, []).append(round(1000.0 * float(v), 3))
    return out


def shield_levels(plans) -> dict[str, int]:
    """How often each shield level was the last one applied at a step (`none` where it did not intervene)."""
    out: dict[str, int] = {}
    for p in plans:
        if p is not None and "shield_level" in p.info:
            out[p.info["shield_level"]] = out.get(p.info["shield_level"], 0) + 1
    return out


def _action_of(verification: dict) -> str | None:
    a = verification.get("action")
    return None if not a else a["claimed"].split(" ")[0]


def llm_calls(history) -> list[dict]:
    """One entry per LLM call: iteration, time, chain text, the planner's check line, its claims checked
    against the scene (None: the answer did not parse) and the final action against the executed plan."""
    out = []
    for i, p in enumerate(history.plans):
        if p is None or not p.info.get("llm_call"):
            continue
        ver = p.info.get("verification")
        executed = None
        action = _action_of(ver) if ver else None
        if action is not None:
            c = check_action(action, p.times, p.poses)
            executed = None if c is None else {"field": "action_executed", "claimed": c.claimed, "actual": c.actual,
                                               "ok": c.ok}
        out.append({"iteration": i, "time_s": float(history.times[i]), "chain": p.info.get("chain") or "",
                    "chain_check": p.info.get("chain_check") or "", "shield_step": p.info.get("shield_step") or "",
                    "selected": p.info.get("selected"), "parsed": bool(p.info.get("llm_parsed", ver is not None)),
                    "verification": ver, "action_executed": executed})
    return out


def _xy(poses, every: int = 1) -> list | None:
    if poses is None:
        return None
    a = np.asarray(poses, dtype=np.float64)[::every, :2]
    return np.round(a, 2).tolist()


def build_trace(history, calls: list[dict], every: int = TRACE_EVERY) -> dict:
    """The run, every `every`-th iteration, rounded to cm: ego pose and speed, the valid agents (index into
    agent_ids, x, y, heading), the light states, and the plans of that step (the LLM's proposal, the shield's
    output, the executed plan). The map comes from the scenario itself when the page is drawn."""
    frames = []
    S = history.num_iterations
    for i in list(range(0, S, every)) + ([S - 1] if (S - 1) % every else []):
        ego = history.ego_states[i]
        valid = np.nonzero(history.agent_valid[i])[0]
        ag = history.agent_states[i, valid][:, :3]
        frame = {"i": int(i), "t": round(float(history.times[i]), 2),
                 "ego": [round(float(ego[0]), 2), round(float(ego[1]), 2), round(float(ego[2]), 3),
                         round(float(np.hypot(ego[3], ego[4])), 2)],
                 "agents": [[int(k), round(float(a[0]), 2), round(float(a[1]), 2), round(float(a[2]), 3)]
                            for k, a in zip(valid, ag)],
                 "lights": np.asarray(history.light_states[i]).astype(int).tolist()}
        p = history.plans[i] if i < len(history.plans) else None
        if p is not None:
            info = p.info
            frame.update(source=info.get("source"), level=info.get("shield_level"), selected=info.get("selected"),
                         plan=_xy(p.poses, TRACE_PLAN_EVERY))
            if info.get("chain"):  # the step's proposal is the LLM's (executed or not: selection may prefer rules)
                frame["proposal"] = _xy(info.get("proposal_poses"))
                frame["shielded"] = _xy(info.get("shielded_poses"))
        frames.append(frame)
    return {"every": every, "agent_ids": np.asarray(history.agent_ids).astype(int).tolist(),
            "agent_types": np.asarray(history.agent_types).astype(int).tolist(),
            "agent_sizes": np.round(np.asarray(history.agent_sizes, dtype=np.float64), 2).tolist(),
            "light_lane_ids": np.asarray(history.light_lane_ids).astype(int).tolist(),
            "frames": frames, "calls": calls}


def job_extras(history, scenario, trace: bool = False) -> dict:
    """The row's extras (JSON-ready). `stage_samples_ms` are timings: the caller puts them with the other
    timings of the row (they differ from run to run); the rest is deterministic."""
    calls = llm_calls(history)
    acc = faithfulness.empty()
    for c in calls:
        faithfulness.count_call(acc, c["verification"], c["action_executed"], c["parsed"])
    red = red_light_violations(scenario, history.ego_states, history.light_lane_ids, history.light_states)
    out = {"red_light_violations": red, "shield_levels": shield_levels(history.plans),
           "faithfulness": acc if calls else None, "stage_samples_ms": {
               **stage_samples_ms(history.plans),
               "step": np.round(1000.0 * np.asarray(history.planner_runtimes_s, dtype=np.float64), 3).tolist()}}
    if trace:
        out["trace"] = build_trace(history, calls)
    return out
