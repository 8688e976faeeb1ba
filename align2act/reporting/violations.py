"""Red-light violations of a simulated ego: the front bumper crossing a stop line, in the direction of the lane
it stops, while that lane's light is red. nuPlan's closed-loop score has no such term; the report counts it.

The lane a crossing is judged by is the controlled lane the ego drives into (the one nearest its pose a
couple of seconds later): at a junction one stop line stops several connectors (left, straight, right) whose
lights may differ.
"""

from __future__ import annotations

import numpy as np

from ..core.polyline import polyline_arclength, project_to_polyline
from ..core.types import LightState

LOOK_AHEAD_STEPS = 20  # 2 s after the crossing: far enough into the connector to tell which one it is


def _segments_cross(p0: np.ndarray, p1: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """For segments p0[k] -> p1[k] (K, 2) and one segment a -> b: whether each crosses it (touching counts)."""
    def cross(o, u, v):
        return (u[..., 0] - o[..., 0]) * (v[..., 1] - o[..., 1]) - (u[..., 1] - o[..., 1]) * (v[..., 0] - o[..., 0])

    d1, d2 = cross(a, b, p0), cross(a, b, p1)
    d3, d4 = cross(p0, p1, a[None]), cross(p0, p1, b[None])
    return (d1 * d2 <= 0) & (d3 * d4 <= 0) & ~((d1 == 0) & (d2 == 0))


def front_bumper(ego_states: np.ndarray, front_length: float) -> np.ndarray:
    """`(S, 2)` front bumper centre of rear-axle states `(S, 3+)`."""
    h = ego_states[:, 2]
    return ego_states[:, :2] + front_length * np.column_stack([np.cos(h), np.sin(h)])


def _lane_fit(lane, pose: np.ndarray) -> float:
    """Distance (m) of `pose` to the lane's centerline plus a heading mismatch term (1 m per 0.5 rad)."""
    line = lane.centerline
    cum = polyline_arclength(line)
    _, d, seg = project_to_polyline(pose[None, :2], line, cum, ends="clamp", lateral="foot")
    j = int(np.clip(seg[0], 0, len(line) - 2))
    tangent = line[j + 1] - line[j]
    dh = pose[2] - np.arctan2(tangent[1], tangent[0])
    return float(abs(d[0]) + 2.0 * abs(np.arctan2(np.sin(dh), np.cos(dh))))


def red_light_violations(scenario, ego_states: np.ndarray, light_lane_ids: np.ndarray,
                         light_states: np.ndarray) -> list[dict]:
    """Every crossing of a stop line on red: `{"iteration", "stop_line", "lane"}` (iteration: the step whose
    motion crosses it). `ego_states (S, 3+)` rear axle, `light_states (S, L)` for `light_lane_ids (L,)`."""
    ego = np.asarray(ego_states, dtype=np.float64)
    if len(ego) < 2 or not len(scenario.map.stop_lines) or not len(light_lane_ids):
        return []
    front = front_bumper(ego, scenario.vehicle.front_length)
    col = {int(lane): j for j, lane in enumerate(np.asarray(light_lane_ids).tolist())}
    lanes = scenario.map.lanes
    out = []
    for sl in scenario.map.stop_lines:
        controlled = [i for i in sl.lane_ids if i in col and i in lanes]
        if not controlled:
            continue
        a, b = sl.line[0], sl.line[1]
        for k in np.nonzero(_segments_cross(front[:-1], front[1:], a, b))[0]:
            later = ego[min(int(k) + 1 + LOOK_AHEAD_STEPS, len(ego) - 1), :3]
            lane = min(controlled, key=lambda i: _lane_fit(lanes[i], later))
            line = lanes[lane].centerline
            # crossing the lane's way (a car leaving the junction over the line is not entering on red)
            if float(np.dot(front[k + 1] - front[k], line[-1] - line[0])) <= 0:
                continue
            if int(light_states[k, col[lane]]) == int(LightState.RED):
                out.append({"iteration": int(k), "stop_line": int(sl.id), "lane": int(lane)})
    return sorted(out, key=lambda v: v["iteration"])
