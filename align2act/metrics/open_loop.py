"""Open-loop metrics: ADE, FDE, AHE, FHE and miss rate of the plans against the expert's future.

As nuPlan: every `comparison_frequency` (1 Hz) of simulation, the plan made at that step is sampled at
t = 1, 2, ..., 8 s and compared with the expert at the same times, box centre to box centre
(rear axle + 1.461 m), headings wrapped. Per horizon H ∈ {3, 5, 8} s: ADE = mean displacement over
t <= H, FDE = displacement at H, AHE / FHE the same for |heading error|, and the maximum displacement.
Each term's score is max(0, 1 − mean over horizons and sampled steps / threshold) (8 m, 8 m, 0.8 rad,
0.8 rad). Miss rate per horizon: the share of sampled steps whose maximum displacement exceeds
6 / 8 / 16 m; the miss term is 1 when every horizon's share is <= 0.3, else 0.
OLS = miss × (ADE + FDE + 2·AHE + 2·FHE) / 6.

Where the planner failed (no plan at a step) the plan it last returned is used, shifted in time, as the
simulator keeps executing it; before any plan, the step counts with infinite error. Expert samples
beyond the log's end, or where the log has no ego, are left out of that step's averages.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..frames import rear_axle_to_center, wrap_angle
from ..vehicle import PACIFICA, VehicleParameters

HORIZONS_S = (3, 5, 8)
COMPARISON_FREQUENCY_HZ = 1
THRESHOLDS = {"ade": 8.0, "fde": 8.0, "ahe": 0.8, "fhe": 0.8}
MISS_THRESHOLDS_M = (6.0, 8.0, 16.0)
MAX_MISS_RATE = 0.3
OLS_WEIGHTS = {"ade": 1.0, "fde": 1.0, "ahe": 2.0, "fhe": 2.0}


@dataclass
class OpenLoopResult:
    """scores: term -> score in [0, 1] (ade, fde, ahe, fhe, miss_rate); errors: term -> mean error per horizon;
    miss_rates per horizon; ols; sampled_iterations."""

    scores: dict[str, float]
    errors: dict[str, dict[int, float]]
    miss_rates: dict[int, float]
    ols: float
    sampled_iterations: list[int] = field(default_factory=list)


def _plan_at(plans: list, k: int):
    """The plan executed at step k: the one made there, else the last one made before (with its age, s)."""
    for j in range(min(k, len(plans) - 1), -1, -1):
        if plans[j] is not None:
            return plans[j], j
    return None, -1


def open_loop_errors(plans: list, expert_poses: np.ndarray, expert_valid: np.ndarray, start_index: int,
                     dt: float, vehicle: VehicleParameters = PACIFICA, horizons=HORIZONS_S,
                     frequency: int = COMPARISON_FREQUENCY_HZ) -> tuple[list[int], dict[str, np.ndarray]]:
    """Per-horizon errors `(H, F)` for the sampled steps.

    plans: Plan or None per planner call (iteration 0..); expert_poses: (T, 3) rear-axle poses of the whole
    log with expert_valid (T,); start_index: the log frame of iteration 0; dt: the log step (s).
    Returns the sampled iterations and arrays ade, fde, ahe, fhe, max_de of shape (len(horizons), F)."""
    step = int(round(1.0 / (frequency * dt)))
    max_h = max(horizons)
    offsets = np.arange(1, max_h * frequency + 1) / frequency  # s: 1, 2, ..., 8
    sampled = list(range(0, len(plans), step))
    out = {name: np.full((len(horizons), len(sampled)), np.inf) for name in ("ade", "fde", "ahe", "fhe", "max_de")}
    centers = rear_axle_to_center(expert_poses, vehicle.rear_axle_to_center)
    t_frames = len(expert_poses)
    for f, k in enumerate(sampled):
        plan, j = _plan_at(plans, k)
        if plan is None:
            continue
        frames = start_index + k + np.rint(offsets / dt).astype(np.int64)
        ok = frames < t_frames
        ok[ok] = expert_valid[frames[ok]]
        if not np.any(ok):
            out_nan = np.nan
            for name in out:
                out[name][:, f] = out_nan
            continue
        planned = rear_axle_to_center(plan.interpolate(offsets + (k - j) * dt), vehicle.rear_axle_to_center)
        exp = centers[np.where(ok, frames, 0)]
        disp = np.where(ok, np.hypot(planned[:, 0] - exp[:, 0], planned[:, 1] - exp[:, 1]), np.nan)
        head = np.where(ok, np.abs(wrap_angle(planned[:, 2] - exp[:, 2])), np.nan)
        for h_i, h in enumerate(horizons):
            n = int(h * frequency)
            d, a = disp[:n], head[:n]
            if np.all(np.isnan(d)):
                for name in out:
                    out[name][h_i, f] = np.nan
                continue
            last = int(np.nonzero(~np.isnan(d))[0][-1])
            out["ade"][h_i, f] = np.nanmean(d)
            out["fde"][h_i, f] = d[last]
            out["ahe"][h_i, f] = np.nanmean(a)
            out["fhe"][h_i, f] = a[last]
            out["max_de"][h_i, f] = np.nanmax(d)
    return sampled, out


def open_loop_from_errors(sampled: list[int], errors: dict[str, np.ndarray], horizons=HORIZONS_S,
                          thresholds=None, miss_thresholds=MISS_THRESHOLDS_M,
                          max_miss_rate: float = MAX_MISS_RATE) -> OpenLoopResult:
    """Scores and OLS from per-horizon errors (open_loop_errors)."""
    thresholds = THRESHOLDS if thresholds is None else thresholds
    keep = ~np.all(np.isnan(errors["ade"]), axis=0)  # steps with any expert future
    if not np.any(keep):  # nothing to compare: no plan, or no expert future at all
        zero = {name: 0.0 for name in (*thresholds, "miss_rate")}
        return OpenLoopResult(zero, {n: {} for n in thresholds}, {}, 0.0, [int(k) for k in sampled])
    scores: dict[str, float] = {}
    per_h: dict[str, dict[int, float]] = {}
    for name, limit in thresholds.items():
        e = errors[name][:, keep]
        mean = float(np.nanmean(e)) if e.size and not np.all(np.isnan(e)) else 0.0
        scores[name] = max(0.0, 1.0 - mean / limit) if np.isfinite(mean) else 0.0
        per_h[name] = {int(h): (float(np.nanmean(e[i])) if e.shape[1] else 0.0) for i, h in enumerate(horizons)}
    maxde = errors["max_de"][:, keep]
    rates = {int(h): (float(np.mean(np.nan_to_num(maxde[i], nan=0.0) > miss_thresholds[i])) if maxde.shape[1] else 0.0)
             for i, h in enumerate(horizons)}
    scores["miss_rate"] = float(all(r <= max_miss_rate for r in rates.values()))
    weighted = sum(OLS_WEIGHTS[n] * scores[n] for n in OLS_WEIGHTS) / sum(OLS_WEIGHTS.values())
    return OpenLoopResult(scores, per_h, rates, scores["miss_rate"] * weighted, [int(k) for k in sampled])


def open_loop_metrics(history, scenario, **params) -> OpenLoopResult:
    """Open-loop metrics of a SimulationHistory's plans against its scenario's logged expert."""
    sampled, errors = open_loop_errors(history.plans, scenario.ego_states[:, :3], scenario.ego_valid,
                                       scenario.start_index, scenario.dt, scenario.vehicle)
    return open_loop_from_errors(sampled, errors, **params)
