"""Building blocks shared by the scenario types: roads with background traffic, signalised junctions."""

from __future__ import annotations

import numpy as np

from ...types import LightState
from ..agents import parked, vehicle_on_path, walker
from ..generator import DT, N_FRAMES, Draft, signal_states
from ..paths import ArcPath
from ..roads import (
    LANE_WIDTH,
    Intersection,
    Road,
    curve_profile,
    join_paths,
    offset_path,
    path_from_curvature,
    straight_path,
)

T_ALL = N_FRAMES * DT


def vehicle_kind(rng: np.random.Generator, heavy: float = 0.15) -> str:
    r = rng.uniform()
    if r < heavy * 0.6:
        return "truck"
    if r < heavy:
        return "bus"
    return "car" if r < 0.7 else "suv"


def make_road(d: Draft, forward: int, backward: int, limit: float, length: float, curve: list | None = None,
              shoulder: float = 2.5, lane_width: float = LANE_WIDTH, start=(0.0, 0.0, 0.0), ramp: float = 30.0) -> Road:
    """A road from `start`: straight, or following `curve` [(length, curvature), ...] sections."""
    start = np.asarray(start, float)
    if curve:
        ref = path_from_curvature(start, curve_profile(curve, ds=0.5, ramp=ramp), 0.5)
    else:
        ref = straight_path(start, length, 2.0)
    return d.builder.add_road(ref, forward, backward, lane_width, limit, shoulder=shoulder)


def lane_path(d: Draft, lane_id: int) -> ArcPath:
    return ArcPath(d.builder.lane_path(lane_id), resample=0.5)


def oncoming_traffic(d: Draft, road: Road, limit: float, count: int, s_range: tuple[float, float]) -> None:
    """Vehicles (cars, trucks, buses) in the opposite lanes, spread over `s_range` of the backward lanes."""
    rng = d.rng
    for lane_id in road.backward:
        p = lane_path(d, lane_id)
        s_pos = np.sort(rng.uniform(*s_range, size=count))
        speed = float(rng.uniform(0.75, 0.95) * limit)
        last = -np.inf
        for s0 in s_pos:
            kind = vehicle_kind(rng)
            if s0 - last < 18.0:
                continue
            last = s0
            d.add(vehicle_on_path(rng, p, d.n, DT, s0, speed, kind=kind))  # one speed per lane: no rear-ending


def side_lane_traffic(d: Draft, lane_id: int, speed: float, s_positions: list[float], heavy: float = 0.15) -> None:
    """Vehicles in a lane next to the ego at one common speed profile (they never close on each other)."""
    rng = d.rng
    p = lane_path(d, lane_id)
    for s0 in s_positions:
        d.add(vehicle_on_path(rng, p, d.n, DT, float(s0), speed, kind=vehicle_kind(rng, heavy)))


def kerb_life(d: Draft, road: Road, s_range: tuple[float, float], parked_cars: int = 3, pedestrians: int = 3,
              cyclists: int = 0, shoulder: float = 2.5, keep_clear: list[tuple[float, float]] = ()) -> None:
    """Parked cars on the shoulder, pedestrians walking on the sidewalk, cyclists on the shoulder."""
    rng = d.rng
    ref = ArcPath(road.reference, resample=1.0)
    n_f = len(road.forward)
    w = road.lane_width
    used: list[float] = []
    for _ in range(parked_cars):
        s = float(rng.uniform(*s_range))
        if any(abs(s - u) < 8.0 for u in used) or any(lo <= s <= hi for lo, hi in keep_clear):
            continue
        used.append(s)
        pose = offset_path(ref.poses(np.array([s])), -(n_f * w + shoulder / 2))[0]
        d.add(parked(rng, pose, d.n, kind="car" if rng.uniform() < 0.8 else "suv"))
    for _ in range(pedestrians):
        s = float(rng.uniform(*s_range))
        side = -(n_f * w + shoulder + 1.5) if rng.uniform() < 0.6 else (len(road.backward) * w + 1.5)
        walk = float(rng.uniform(1.0, 1.5)) * T_ALL * (1 if rng.uniform() < 0.5 else -1) * 0.9
        a = offset_path(ref.poses(np.array([s])), side)[0, :2]
        b = offset_path(ref.poses(np.array([s + walk])), side)[0, :2]
        d.add(walker(rng, a, b, d.n, DT, float(rng.uniform(0, 3)), float(rng.uniform(1.0, 1.4))))
    if cyclists:
        p = ArcPath(offset_path(road.reference, -(n_f * w + shoulder / 2)), resample=0.5)
        speed = float(rng.uniform(3.5, 5.5))
        for s0 in np.sort(rng.uniform(*s_range, size=cyclists)):
            d.add(vehicle_on_path(rng, p, d.n, DT, float(s0), speed, kind="bicycle"))


# -------------------------------------------------------------------------------------- junctions
GROUPS = {"S": "NS", "N": "NS", "E": "EW", "W": "EW"}


def set_signals(d: Draft, inter: Intersection, greens: dict[str, list[tuple[float, float]]]) -> None:
    """Lights for every incoming lane and its connectors: `greens` per group ("NS", "EW") as time windows."""
    for arm in inter.arms.values():
        states = signal_states(greens.get(GROUPS[arm.name], []))
        for lane_id in arm.incoming:
            d.lights[lane_id] = states
        for (lin, _), cid in inter.connectors.items():
            if lin in arm.incoming:
                d.lights[cid] = states


def junction_route(inter: Intersection, arm_in: str, arm_out: str, lane_index: int = 0) -> list[int]:
    a, b = inter.arms[arm_in], inter.arms[arm_out]
    for (lin, lout), cid in inter.connectors.items():
        if lin in a.incoming and lout in b.outgoing and (
                lane_index < 0 or lin == a.incoming[min(lane_index, len(a.incoming) - 1)]):
            return [lin, cid, lout]
    raise ValueError(f"no connector from {arm_in} to {arm_out}")


def junction_path(d: Draft, lanes: list[int]) -> ArcPath:
    return ArcPath(join_paths([d.builder.lane_path(i) for i in lanes]), resample=0.5)


def cross_flow(d: Draft, inter: Intersection, arms: tuple[str, ...], green_until: float, speed: float,
               count: int, lane_index: int = 0) -> None:
    """Straight-through traffic on `arms` whose light is green until `green_until` (s): vehicles that pass
    their stop line at least 1 s before the yellow, then a queue that stops at the line."""
    rng = d.rng
    for name in arms:
        if name not in inter.arms:
            continue
        opposite = {"N": "S", "S": "N", "E": "W", "W": "E"}[name]
        if opposite not in inter.arms:
            continue
        lanes = junction_route(inter, name, opposite, lane_index)
        p = junction_path(d, lanes)
        s_line = _len(d, lanes[0])
        t_pass = np.sort(rng.uniform(0.0, max(0.5, green_until - 1.5 - 0.5), size=count))
        last = -np.inf
        for tp in t_pass:
            if tp - last < 2.0:
                continue
            last = tp
            s0 = s_line - speed * tp + 2.5  # its front reaches the line at tp
            d.add(vehicle_on_path(rng, p, d.n, DT, s0, speed, kind=vehicle_kind(rng, 0.1)))
        # the first car that would not make it waits at the line
        if green_until < T_ALL and rng.uniform() < 0.8:
            kind = "car"
            d.add(vehicle_on_path(rng, p, d.n, DT, s_line - 4.0, 0.0, kind=kind, size=(4.6, 1.9)))


def _len(d: Draft, lane_id: int) -> float:
    from ..paths import ArcPath as P
    return P(d.builder.lane_path(lane_id), resample=None).length


def stop_line_s(d: Draft, lanes: list[int]) -> float:
    """Arc length of the end of the first (incoming) lane along the route lanes."""
    return _len(d, lanes[0])


RED = int(LightState.RED)
GREEN = int(LightState.GREEN)
