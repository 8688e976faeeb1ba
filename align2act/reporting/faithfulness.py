"""Reasoning faithfulness: does what the chain says hold on the scene, and does the plan do what it says?

Per LLM call the planner stores its chain's claims checked against the scene (align2act/pipeline/verify.py:
light, stop line, hazards, speed state, maneuver against the route, the final action against the model's own
trajectory). Here they are counted, per call and summed per job and per planner, together with one check
made after the fact: the final action against the plan that was executed at that step (after the shield,
the MPC and the candidate selection), i.e. whether the system did what the reasoning said.

Counts, not rates, are stored (they sum over jobs); `rates` turns a sum into the shares the report prints.
"""

from __future__ import annotations

FIELDS = ("light", "stop_line", "speed_state", "maneuver", "action")


def empty() -> dict:
    return {"calls": 0, "parse_failures": 0, "verified_calls": 0, "unverified_calls": 0, "unsupported_caution": 0,
            "fields": {f: {"checked": 0, "false": 0} for f in FIELDS},
            "hazards": {"claimed": 0, "actual": 0, "true_positive": 0},
            "action_executed": {"checked": 0, "false": 0}}


def count_call(acc: dict, verification: dict | None, action_executed: dict | None = None,
               parsed: bool = True) -> dict:
    """Add one LLM call to `acc` (in place; returned). `verification`: Verification.to_dict(), None for a call
    that was not checked (its answer did not parse, `parsed=False`, or the proposer gave no prompt to check it
    against); `action_executed`: a ClaimCheck dict of the action against the executed plan."""
    acc["calls"] += 1
    if not parsed:
        acc["parse_failures"] += 1
        return acc
    if verification is None:
        acc["unverified_calls"] = acc.get("unverified_calls", 0) + 1
        return acc
    acc["verified_calls"] += 1
    acc["unsupported_caution"] += int(bool(verification.get("unsupported")))
    checks = list(verification.get("checks") or [])
    if verification.get("action"):
        checks.append(verification["action"])
    for c in checks:
        f = acc["fields"].get(c["field"])
        if f is None:  # hazards are counted as sets below
            continue
        f["checked"] += 1
        f["false"] += int(not c["ok"])
    claimed = set(verification.get("hazards_claimed") or [])
    actual = set(verification.get("hazards_actual") or [])
    h = acc["hazards"]
    h["claimed"] += len(claimed)
    h["actual"] += len(actual)
    h["true_positive"] += len(claimed & actual)
    if action_executed is not None:
        acc["action_executed"]["checked"] += 1
        acc["action_executed"]["false"] += int(not action_executed["ok"])
    return acc


def merge(items) -> dict:
    """The sum of several counts (jobs of one planner); rows without counts (other planners) are skipped."""
    out = empty()
    for it in items:
        if not it:
            continue
        for k in ("calls", "parse_failures", "verified_calls", "unverified_calls", "unsupported_caution"):
            out[k] += it.get(k, 0)
        for f, c in (it.get("fields") or {}).items():
            dst = out["fields"].setdefault(f, {"checked": 0, "false": 0})
            dst["checked"] += c["checked"]
            dst["false"] += c["false"]
        for k in out["hazards"]:
            out["hazards"][k] += (it.get("hazards") or {}).get(k, 0)
        for k in out["action_executed"]:
            out["action_executed"][k] += (it.get("action_executed") or {}).get(k, 0)
    return out


def _ratio(num: int, den: int) -> float | None:
    return None if den == 0 else num / den


def rates(acc: dict) -> dict:
    """Shares in [0, 1] (None where nothing was checked): per field the share of claims that hold, hazard
    precision and recall, the action against the executed plan, and the share of calls with unsupported caution."""
    out = {f"{f}_correct": _ratio(c["checked"] - c["false"], c["checked"]) for f, c in acc["fields"].items()}
    h = acc["hazards"]
    out["hazard_precision"] = _ratio(h["true_positive"], h["claimed"])
    out["hazard_recall"] = _ratio(h["true_positive"], h["actual"])
    a = acc["action_executed"]
    out["action_executed_correct"] = _ratio(a["checked"] - a["false"], a["checked"])
    out["unsupported_caution_share"] = _ratio(acc["unsupported_caution"], acc["verified_calls"])
    return out
