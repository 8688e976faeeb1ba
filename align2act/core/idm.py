"""The Intelligent Driver Model, once, for every user: reactive agents, the `idm` baseline planner and the
shield's rule proposals. Pure functions over arrays (any broadcastable shapes: agents, proposals, steps);
each user keeps its own parameter values in an `IDMParams`.

    accel = free_road_accel(v, v_target) - interaction_accel(v, v - v_lead, gap)

free road (plain IDM): a (1 - (v / v_target)^delta); interaction: a (s* / gap)^2 with the desired gap
s* = s0 + v T + v dv / (2 sqrt(a b)). Two variants, as parameters: `gentle_above_target` (above the target
speed brake towards it, at most b, instead of the plain -a (v / v_target)^delta that explodes when the target
is far below the speed), `clamp_dynamic_gap` (Treiber's s* = s0 + max(0, ...), so that a faster leader never
asks for braking; nuPlan leaves it unclamped)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class IDMParams:
    """target_speed m/s (where the caller has no other target), min_gap s0 m, headway T s, accel_max a and
    decel_max b m/s^2 (b: the comfortable deceleration of the desired gap, and the bound of `idm_accel`),
    delta the free-road exponent; gap_floor: the gap divided by is at least this (None: min_gap, as nuPlan)."""

    target_speed: float = 10.0
    min_gap: float = 1.0
    headway: float = 1.5
    accel_max: float = 1.0
    decel_max: float = 2.0
    delta: float = 4.0
    gentle_above_target: bool = False
    clamp_dynamic_gap: bool = False
    gap_floor: float | None = None
    root: float = field(init=False, repr=False, compare=False)    # 2 sqrt(a b), once

    def __post_init__(self):
        for name in ("min_gap", "headway", "accel_max", "decel_max", "delta", "target_speed"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0) and not (name in ("min_gap", "headway") and value == 0):
                raise ValueError(f"IDMParams.{name}: expected a finite value > 0, got {value!r}")
        if self.gap_floor is not None and not (math.isfinite(self.gap_floor) and self.gap_floor > 0):
            raise ValueError(f"IDMParams.gap_floor: expected None or a finite value > 0, got {self.gap_floor!r}")
        object.__setattr__(self, "root", 2.0 * math.sqrt(self.accel_max * self.decel_max))


def free_road_accel(v, v_target, p: IDMParams):
    """Acceleration on a free road towards v_target (> 0)."""
    r = np.power(np.divide(v, v_target), p.delta)
    if not p.gentle_above_target:
        return p.accel_max * (1.0 - r)
    if r.max() <= 1.0:           # the usual case: nobody above its target
        return p.accel_max - p.accel_max * r
    return np.where(r <= 1.0, p.accel_max - p.accel_max * r, p.decel_max / np.maximum(r, 1.0) - p.decel_max)


def desired_gap(v, dv, p: IDMParams, min_gap=None):
    """s*: the gap wanted at speed v closing at dv (= v - leader's speed); min_gap overrides s0 (a stop line
    keeps another margin than a car)."""
    s0 = p.min_gap if min_gap is None else min_gap
    if p.clamp_dynamic_gap:
        return s0 + np.maximum(v * p.headway + v * dv / p.root, 0.0)
    return s0 + v * p.headway + v * dv / p.root


def _gap_ratio(v, dv, gap, p: IDMParams, min_gap=None):
    floor = p.min_gap if p.gap_floor is None else p.gap_floor
    return desired_gap(v, dv, p, min_gap) / np.maximum(gap, floor)


def interaction_accel(v, dv, gap, p: IDMParams, min_gap=None):
    """The braking the leader asks for, a (s* / gap)^2 (>= 0; 0 for an infinite gap); gap from the front
    bumper to the leader's rear, floored at gap_floor."""
    q = _gap_ratio(v, dv, gap, p, min_gap)
    return p.accel_max * (q * q)


def idm_accel(v, v_target, gap, lead_speed, p: IDMParams):
    """The IDM acceleration behind one leader, bounded to [-decel_max, accel_max]."""
    q = _gap_ratio(v, v - lead_speed, gap, p)
    if p.gentle_above_target:
        a = free_road_accel(v, v_target, p) - p.accel_max * (q * q)
    else:
        a = p.accel_max * (1.0 - np.power(np.divide(v, v_target), p.delta) - q * q)
    return np.clip(a, -p.decel_max, p.accel_max)


def idm_rollout(v0, v_target, lead_gap, lead_speed, p: IDMParams, dt: float, steps: int, stop_short: float = 0.1):
    """Roll the IDM forward behind a leader that keeps its speed, for K vehicles at once (nuPlan's forward
    Euler: position advanced with the speed at the start of the step, speed floored at 0), never closer to the
    leader than `stop_short`. v0, v_target, lead_gap (front bumper to the leader now; inf: none), lead_speed:
    (K,) or scalars. Returns s, v: (K, steps + 1) with s[:, 0] = 0, v[:, 0] = v0."""
    v0, v_target, lead_gap, lead_speed = np.broadcast_arrays(*(np.atleast_1d(np.asarray(x, float))
                                                               for x in (v0, v_target, lead_gap, lead_speed)))
    k = v0.size
    s = np.zeros((k, steps + 1))
    v = np.zeros((k, steps + 1))
    v[:, 0] = v0
    lead = lead_gap.astype(float)
    for i in range(steps):
        si, vi = s[:, i], v[:, i]
        a = idm_accel(vi, v_target, lead - si, lead_speed, p)
        s_next = si + dt * vi
        v_next = np.maximum(vi + dt * a, 0.0)
        lead = lead + lead_speed * dt
        limit = np.maximum(si, lead - stop_short)   # never drive into the leader
        over = s_next > limit
        s[:, i + 1] = np.where(over, limit, s_next)
        v[:, i + 1] = np.where(over, np.minimum(v_next, (limit - si) / dt), v_next)
    return s, v
