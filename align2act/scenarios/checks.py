"""Checks every generated scenario passes: the logged expert never collides, keeps a safe time to
collision, stays in the drivable area, obeys red lights and speed limits, and drives comfortably."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from ..frames import box_corners, ego_corners, rear_axle_to_center
from ..scenario import Scenario
from ..types import EgoIndex, LightState
from .paths import ArcPath

# raw-signal bounds, inside nuPlan's comfort limits (which apply to Savitzky-Golay-filtered signals)
COMFORT = {"lon_accel": (-3.8, 2.3), "lat_accel": 4.4, "jerk": 4.0, "yaw_rate": 0.85, "yaw_accel": 1.7}


@dataclass
class CheckReport:
    failures: list[str]

    @property
    def ok(self) -> bool:
        return not self.failures


def boxes_overlap(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Separating-axis test for oriented boxes given as corners `(..., 4, 2)`; broadcasts; -> bool `(...)`."""
    overlap = np.ones(np.broadcast_shapes(a.shape[:-2], b.shape[:-2]), bool)
    for box in (a, b):
        for e in (1, 2):
            axis = box[..., e, :] - box[..., e - 1, :]
            axis = axis / np.maximum(np.linalg.norm(axis, axis=-1, keepdims=True), 1e-12)
            pa = np.einsum("...kd,...d->...k", a, axis)
            pb = np.einsum("...kd,...d->...k", b, axis)
            sep = (pa.max(-1) < pb.min(-1)) | (pb.max(-1) < pa.min(-1))
            overlap &= ~sep
    return overlap


def check_scenario(scenario: Scenario, path: ArcPath | None = None, limits: np.ndarray | None = None,
                   collision_margin: float = 0.3, ttc_s: float = 1.0) -> CheckReport:
    """Run every check over the whole log; return the failures (empty = clean)."""
    fails: list[str] = []
    ego = scenario.ego_states
    poses = ego[:, :3]
    t_all = len(poses)
    # collisions with a safety margin, over every frame
    ag = scenario.agents
    if len(ag.ids):
        ec = ego_corners(poses, scenario.vehicle, collision_margin)  # (T, 4, 2)
        ac = box_corners(ag.states[..., :3], ag.sizes[None, :, 0], ag.sizes[None, :, 1])  # (T, N, 4, 2)
        hit = boxes_overlap(ec[:, None], ac) & ag.valid
        if np.any(hit):
            k, i = np.argwhere(hit)[0]
            fails.append(f"collision: expert within {collision_margin} m of agent {int(ag.ids[i])} at frame {int(k)}")
        # constant-velocity time-to-collision over the simulated frames (nuPlan: >= 0.95 s), all at once
        speed = ego[:, EgoIndex.VELOCITY_X]
        ks = np.arange(scenario.start_index, scenario.end_index + 1)
        near = ag.valid[ks] & (np.linalg.norm(ag.states[ks, :, :2] - poses[ks, None, :2], axis=2) < 40)
        near &= (speed[ks] >= 0.05)[:, None]
        fk, fi = np.nonzero(near)
        if len(fk):
            taus = np.arange(1, int(round(ttc_s / scenario.dt)) + 1) * scenario.dt
            kk = ks[fk]
            h = poses[kk, 2]
            ep = np.stack([poses[kk, None, 0] + (speed[kk] * np.cos(h))[:, None] * taus,
                           poses[kk, None, 1] + (speed[kk] * np.sin(h))[:, None] * taus,
                           np.broadcast_to(h[:, None], (len(kk), len(taus)))], -1)  # (P, K, 3)
            st = ag.states[kk, fi]  # (P, 5)
            apos = np.stack([st[:, None, 0] + st[:, None, 3] * taus, st[:, None, 1] + st[:, None, 4] * taus,
                             np.broadcast_to(st[:, None, 2], (len(kk), len(taus)))], -1)
            sizes = ag.sizes[fi]
            hit = boxes_overlap(ego_corners(ep, scenario.vehicle),
                                box_corners(apos, sizes[:, None, 0], sizes[:, None, 1]))
            if np.any(hit):
                p_, j = np.argwhere(hit)[0]
                fails.append(f"ttc: expert would hit agent {int(ag.ids[fi[p_]])} within {taus[j]:.1f} s at frame "
                             f"{int(kk[p_])}")
    # drivable area: every corner inside
    corners = ego_corners(poses, scenario.vehicle).reshape(-1, 2)
    inside = shapely.contains_xy(scenario.map.drivable_geometry, corners[:, 0], corners[:, 1])
    if not np.all(inside):
        k = int(np.argmax(~inside)) // 4
        fails.append(f"drivable area: expert corner outside at frame {k}")
    # red lights: the front bumper must not cross a stop line on the route while its light is red
    if path is not None:
        front = path.project(rear_axle_to_center(poses, scenario.vehicle.front_length)[:, :2])[0]
        for sl in scenario.map.stop_lines:
            lanes = [i for i in sl.lane_ids if i in scenario.route.lane_ids]
            if not lanes:
                continue
            s_line, lat = path.project(sl.line.mean(axis=0, keepdims=True))
            if abs(lat[0]) > 8.0:
                continue
            crossed = np.nonzero((front[:-1] <= s_line[0]) & (front[1:] > s_line[0]))[0]
            for k in crossed:
                state = scenario.traffic_lights.at(int(k) + 1).state_of(lanes[0])
                if state == LightState.RED:
                    fails.append(f"red light: expert crossed stop line {sl.id} on red at frame {int(k) + 1}")
    # speed limit
    v = ego[:, EgoIndex.VELOCITY_X]
    if limits is not None and path is not None:
        s = path.project(poses[:, :2])[0]
        lim = np.interp(s, path.s, limits)
        if np.any(v > lim + 1e-6):
            k = int(np.argmax(v > lim + 1e-6))
            fails.append(f"speed limit: {v[k]:.2f} m/s over {lim[k]:.2f} at frame {k}")
    if np.any(v < -1e-6):
        fails.append("driving direction: negative speed in the log")
    # comfort on the raw logged signals
    a = ego[:, EgoIndex.ACCELERATION_X]
    lo, hi = COMFORT["lon_accel"]
    dt = scenario.dt
    checks = {
        "lon_accel": np.any((a < lo) | (a > hi)),
        "lat_accel": np.any(np.abs(v * ego[:, EgoIndex.ANGULAR_VELOCITY]) > COMFORT["lat_accel"]),
        "jerk": np.any(np.abs(np.diff(a) / dt) > COMFORT["jerk"]),
        "yaw_rate": np.any(np.abs(ego[:, EgoIndex.ANGULAR_VELOCITY]) > COMFORT["yaw_rate"]),
        "yaw_accel": np.any(np.abs(ego[:, EgoIndex.ANGULAR_ACCELERATION]) > COMFORT["yaw_accel"]),
    }
    fails += [f"comfort: {name} out of bounds" for name, bad in checks.items() if bad]
    if t_all != len(scenario.timestamps):
        fails.append("frames: ego log length differs from timestamps")
    return CheckReport(fails)
