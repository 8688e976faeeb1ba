"""Logged traffic for generated scenarios: vehicles on lane paths, pedestrians, cyclists, parked cars."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..types import AgentType
from .paths import ArcPath

# (length, width) ranges per kind
SIZES = {
    "car": ((4.3, 5.0), (1.8, 2.0)),
    "suv": ((4.8, 5.3), (1.9, 2.1)),
    "truck": ((9.0, 12.0), (2.5, 2.6)),
    "bus": ((12.0, 13.5), (2.55, 2.6)),
    "pedestrian": ((0.5, 0.8), (0.5, 0.8)),
    "bicycle": ((1.7, 1.9), (0.6, 0.8)),
    "cone": ((0.4, 0.5), (0.4, 0.5)),
}
TYPES = {"car": AgentType.VEHICLE, "suv": AgentType.VEHICLE, "truck": AgentType.VEHICLE, "bus": AgentType.VEHICLE,
         "pedestrian": AgentType.PEDESTRIAN, "bicycle": AgentType.BICYCLE, "cone": AgentType.STATIC_OBJECT}


@dataclass
class AgentLog:
    """One logged agent: states `(T, 5)` (box centre, global velocity), valid `(T,)`.

    role: how the expert treats it — "lead" (follow with headway), "yield" (wait until it has left the
    ego's path), or "none" (never in the ego's way by construction; the checks verify it)."""

    kind: str
    size: tuple[float, float]
    states: np.ndarray
    valid: np.ndarray
    role: str = "none"

    @property
    def agent_type(self) -> AgentType:
        return TYPES[self.kind]


def sample_size(rng: np.random.Generator, kind: str) -> tuple[float, float]:
    (l0, l1), (w0, w1) = SIZES[kind]
    return float(rng.uniform(l0, l1)), float(rng.uniform(w0, w1))


def speed_profile(n: int, dt: float, v0: float, schedule: list[tuple[float, float]] | None = None,
                  accel: float = 1.2, decel: float = 2.5, jerk: float = 2.0) -> np.ndarray:
    """Speeds `(n,)` of a smooth driver: from `v0`, at time t_i it starts tracking target v_i
    (schedule [(t_i, v_i), ...]), with bounded acceleration and jerk (so headings stay consistent)."""
    schedule = sorted(schedule or [])
    v = np.empty(n)
    cur, a = float(v0), 0.0
    target = float(v0)
    j = 0
    jdt = jerk * dt
    for k in range(n):  # plain floats: this loop runs for every agent of every scenario
        t = k * dt
        while j < len(schedule) and schedule[j][0] <= t + 1e-9:
            target = float(schedule[j][1])
            j += 1
        v[k] = cur
        # brake/accelerate towards the target with a smooth approach (p-control), bounded in a and jerk
        want = min(max(0.8 * (target - cur), -decel), accel)
        if target <= 0.0:
            want = min(want, -0.4)  # actually come to rest instead of creeping
        if cur <= 0.0 and want < 0:
            want = 0.0
        # ease off near the target so the speed settles without overshoot
        a += min(max(want - a, -jdt), jdt)
        cur = cur + a * dt
        if cur < 0.0:
            cur, a = 0.0, 0.0
    return v


def distance_from_speed(v: np.ndarray, dt: float, s0: float = 0.0) -> np.ndarray:
    return s0 + np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * dt)])


def on_path(path: ArcPath, s: np.ndarray, v: np.ndarray, allow_beyond: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Box-centre states `(T, 5)` and validity `(T,)` of an agent at arc lengths `s (T,)` with speeds `v`."""
    poses = path.poses(s)
    states = np.column_stack([poses, v * np.cos(poses[:, 2]), v * np.sin(poses[:, 2])])
    valid = np.ones(len(s), bool) if allow_beyond else (s >= 0.0) & (s <= path.length)
    return states, valid


def vehicle_on_path(rng: np.random.Generator, path: ArcPath, n: int, dt: float, s0: float, v0: float,
                    schedule: list[tuple[float, float]] | None = None, kind: str = "car", role: str = "none",
                    size: tuple[float, float] | None = None, speeds: np.ndarray | None = None, **kw) -> AgentLog:
    v = speed_profile(n, dt, v0, schedule, **kw) if speeds is None else speeds
    s = distance_from_speed(v, dt, s0)
    states, valid = on_path(path, s, v)
    return AgentLog(kind, size or sample_size(rng, kind), states, valid, role)


def walker(rng: np.random.Generator, start: np.ndarray, end: np.ndarray, n: int, dt: float, t_start: float,
           speed: float, kind: str = "pedestrian", role: str = "none") -> AgentLog:
    """A pedestrian (or cyclist) standing at `start` until `t_start`, then walking straight to `end` and
    standing there. Heading along the walking direction."""
    start, end = np.asarray(start, float), np.asarray(end, float)
    d = end - start
    dist = float(np.linalg.norm(d))
    heading = float(np.arctan2(d[1], d[0]))
    t = np.arange(n) * dt
    ramp = 0.6  # s to reach walking speed (smooth start and stop)
    travel = np.clip(t - t_start, 0.0, None)
    # distance with a smooth ramp-up: speed*(travel - ramp/2*(1-...)) approximated by an integrated ramp
    sp = speed * np.clip(travel / ramp, 0.0, 1.0)
    s = np.concatenate([[0.0], np.cumsum(0.5 * (sp[1:] + sp[:-1]) * dt)])
    s = np.minimum(s, dist)
    v = np.gradient(s, dt)
    pos = start + s[:, None] * (d / max(dist, 1e-9))
    states = np.column_stack([pos, np.full(n, heading), v * np.cos(heading), v * np.sin(heading)])
    return AgentLog(kind, sample_size(rng, kind), states, np.ones(n, bool), role)


def parked(rng: np.random.Generator, pose: np.ndarray, n: int, kind: str = "car") -> AgentLog:
    states = np.tile(np.array([pose[0], pose[1], pose[2], 0.0, 0.0]), (n, 1))
    return AgentLog(kind, sample_size(rng, kind), states, np.ones(n, bool), "none")
