"""Deterministic reference families for tests and benchmarks: cruise, turn, lane change, stop, aggressive.

Each generator returns (Reference, InitialState); the reference is sampled like the LLM's proposal
(16 poses at 0.5 s unless `times` is given).
"""
from __future__ import annotations

import numpy as np

from .types import InitialState, Reference

T16 = np.arange(1, 17) * 0.5


def _along(s: np.ndarray, kappa) -> np.ndarray:
    """Poses (len(s), 3) at arc lengths s along a path from the origin heading +x with curvature kappa(s)."""
    smax = float(max(np.max(s), 0.0)) + 1.0
    sf = np.linspace(0.0, smax, int(smax / 0.05) + 2)
    k = kappa(sf)
    psi = np.concatenate([[0.0], np.cumsum(0.5 * (k[1:] + k[:-1]) * np.diff(sf))])
    x = np.concatenate([[0.0], np.cumsum(0.5 * (np.cos(psi[1:]) + np.cos(psi[:-1])) * np.diff(sf))])
    y = np.concatenate([[0.0], np.cumsum(0.5 * (np.sin(psi[1:]) + np.sin(psi[:-1])) * np.diff(sf))])
    return np.column_stack([np.interp(s, sf, x), np.interp(s, sf, y), np.interp(s, sf, psi)])


def cruise(v=10.0, accel=0.0, times=T16):
    v_t = np.maximum(v + accel * times, 0.0)
    s = np.where(v + accel * times > 0, v * times + 0.5 * accel * times ** 2, v * v / (2 * abs(accel) + 1e-12))
    return Reference(times, _along(s, lambda q: 0 * q), speeds=v_t), InitialState(0, 0, 0, v, accel)


def turn(v=10.0, radius=20.0, angle=np.pi / 2, straight=20.0, times=T16, left=True):
    arc = radius * abs(angle)
    sg = 1.0 if left else -1.0
    kap = lambda q: np.where((q >= straight) & (q <= straight + arc), sg / radius, 0.0)
    return Reference(times, _along(v * times, kap), speeds=np.full_like(times, v)), InitialState(0, 0, 0, v)


def lane_change(v=10.0, offset=3.5, t_mid=3.0, width=1.2, times=T16):
    x = v * times
    z = (times - t_mid) / width
    y = offset / (1 + np.exp(-z))
    dy = offset * np.exp(-z) / (1 + np.exp(-z)) ** 2 / width
    return Reference(times, np.column_stack([x, y, np.arctan2(dy, v)])), InitialState(0, 0, 0, v)


def stop(v=10.0, distance=30.0, times=T16, with_limit=True):
    d = v * v / (2 * distance)  # constant deceleration that stops exactly at `distance`
    ts = v / d
    s = np.where(times < ts, v * times - 0.5 * d * times ** 2, distance)
    ref = Reference(times, _along(s, lambda q: 0 * q), speeds=np.maximum(v - d * times, 0.0),
                    stop_s=distance if with_limit else None)
    return ref, InitialState(0, 0, 0, v, 0.0)


def aggressive(kind: str, v=10.0, times=T16):
    """The deliberately infeasible references of issue 5."""
    if kind == "accel":  # +6 m/s^2
        s = v * times + 3.0 * times ** 2
        return Reference(times, _along(s, lambda q: 0 * q)), InitialState(0, 0, 0, v)
    if kind == "brake":  # -6 m/s^2 to a stop
        ts = v / 6.0
        s = np.where(times < ts, v * times - 3.0 * times ** 2, v * ts - 3.0 * ts ** 2)
        return Reference(times, _along(s, lambda q: 0 * q)), InitialState(0, 0, 0, v)
    if kind == "curvature":  # 0.12 1/m from the start
        return Reference(times, _along(v * times, lambda q: 0 * q + 0.12)), InitialState(0, 0, 0, v)
    if kind == "jump":  # poses jump 5 m sideways half way
        p = _along(v * times, lambda q: 0 * q)
        p[times > 3.0, 1] += 5.0
        return Reference(times, p), InitialState(0, 0, 0, v)
    if kind == "behind":  # the reference runs behind the car
        p = _along(v * times, lambda q: 0 * q)
        p[:, 0] = -5.0 - p[:, 0]
        return Reference(times, p), InitialState(0, 0, 0, v)
    if kind == "nan":
        ref, init = cruise(v)
        ref.poses = ref.poses.copy(); ref.poses[[2, 7, 11]] = np.nan
        return ref, init
    if kind == "all_nan":
        return Reference(times, np.full((len(times), 3), np.nan)), InitialState(0, 0, 0, v)
    raise ValueError(f"aggressive: unknown kind {kind!r}")


AGGRESSIVE_KINDS = ("accel", "brake", "curvature", "jump", "behind", "nan", "all_nan")


def benchmark_set():
    """>= 60 fixed (name, Reference, InitialState) cases over the five families."""
    out = []
    for v in (5.0, 10.0, 15.0, 20.0):
        for a in (-0.5, 0.0, 0.5):
            out.append((f"cruise_v{v:g}_a{a:g}", *cruise(v, a)))
    for v in (6.0, 8.0, 10.0, 12.0):
        for r in (12.0, 25.0, 50.0):
            for left in (True, False):
                out.append((f"turn_v{v:g}_r{r:g}_{'L' if left else 'R'}", *turn(v, r, left=left, straight=30.0)))
    for v in (5.0, 10.0, 15.0):
        for off in (-3.5, 3.5):
            for w in (0.8, 1.5):
                out.append((f"lanechange_v{v:g}_o{off:g}_w{w:g}", *lane_change(v, off, width=w)))
    for v in (5.0, 10.0, 15.0):
        for dist in (15.0, 30.0, 50.0):
            out.append((f"stop_v{v:g}_d{dist:g}", *stop(v, max(dist, v * v / 4.0 + v))))
    for v in (5.0, 12.0):
        for k in AGGRESSIVE_KINDS:
            out.append((f"aggressive_{k}_v{v:g}", *aggressive(k, v)))
    return out
