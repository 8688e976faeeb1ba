"""Rule-based proposals (route centerline and lateral offsets x IDM target speeds) and their scorer.

The PDM-Closed idea: roll out a few candidates with a lead-vehicle- and light-aware IDM, score each with the
shield's own rules (hard gates multiplied by a weighted sum, like nuPlan's CLS) and keep the best. Run with
no LLM this is the `rules` planner; the shield uses it as correction (c)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np
import shapely

from .check import PreparedScene
from .config import ShieldConfig
from .geometry import box_corners, interpolate_polyline, project_to_polyline, rear_axle_to_center, wrap_angle
from .longitudinal import rollout_along
from .motion import Path, derive_motion
from .rules import bounds_violations, pair_distances, traffic_light_rule
from .types import AgentType, EgoSpec, Level, Map, TrafficLights, Agents


@dataclass
class ProposalSet:
    """K rolled-out candidates on a common time grid. times: (T,); poses: (K, T, 3); speeds, accels: (K, T);
    lateral_offsets, speed_fractions: (K,) what each candidate is."""

    times: np.ndarray
    poses: np.ndarray
    speeds: np.ndarray
    accels: np.ndarray
    lateral_offsets: np.ndarray
    speed_fractions: np.ndarray


@dataclass
class Scores:
    """Per candidate (K,): total score in [0, 1] and its parts (gate = product of hard gates)."""

    total: np.ndarray
    gate: np.ndarray
    progress: np.ndarray
    ttc: np.ndarray
    speed_limit: np.ndarray
    comfort: np.ndarray
    distance: np.ndarray          # metres travelled


@dataclass
class RulePlan:
    """The `rules` planner's output: best candidate over the horizon (T = 80 at 0.1 s by default)."""

    times: np.ndarray
    poses: np.ndarray
    speeds: np.ndarray
    accelerations: np.ndarray
    score: float
    lateral_offset: float
    speed_fraction: float
    candidates: ProposalSet
    scores: Scores


def _smooth(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x), 6 * x * (1 - x)


def _base_route(prep: PreparedScene, length: float, cfg: ShieldConfig):
    """Route centerline from the ego's projection forward, sampled every 1 m (straight ahead when there is
    no route). Returns s (S,), xy (S, 2), heading (S,), limit (S,), lateral offset of the ego now."""
    grid = np.arange(0.0, length + 1.0, 1.0)
    default = cfg.proposals.default_speed_limit
    if prep.route_xy is None:
        h = prep.pose0[2]
        xy = prep.pose0[None, :2] + grid[:, None] * np.array([np.cos(h), np.sin(h)])
        return grid, xy, np.full(grid.size, h), np.full(grid.size, default), 0.0
    s0, lat0, _ = project_to_polyline(prep.pose0[None, :2], prep.route_xy, prep.route_s)
    xy, hd = interpolate_polyline(prep.route_xy, prep.route_s, s0[0] + grid)
    lim = prep.speed_limits_at(xy)
    lim = np.where(np.isfinite(lim) & (lim > 0), lim, default)
    return grid, xy, np.unwrap(hd), lim, float(lat0[0])


def generate_rule_proposals(prep: PreparedScene, cfg: Optional[ShieldConfig] = None,
                            times: Optional[np.ndarray] = None) -> ProposalSet:
    """Candidates along the route centerline at lateral offsets x IDM target speeds (fractions of the limit),
    each rolled out with the lead-agent- and red-light-aware IDM (motion at 0.1 s over the horizon), then
    sampled at `times` (default dt * 1..horizon/dt)."""
    cfg = cfg or ShieldConfig()
    pc = cfg.proposals
    steps = int(round(pc.horizon / pc.dt))
    offs = np.asarray(pc.lateral_offsets, float)
    fracs = np.asarray(pc.speed_fractions, float)
    d = np.repeat(offs, fracs.size)
    f = np.tile(fracs, offs.size)
    vmax = max(prep.v0, 1.0)
    length = vmax * pc.horizon + 0.5 * cfg.accel_max * pc.horizon ** 2 + 40.0
    length = min(length, cfg.speed_max * pc.horizon + 40.0)
    gs, gxy, gh, glim, lat0 = _base_route(prep, length, cfg)
    s_blend = max(8.0, prep.v0 * pc.offset_blend)

    def lateral(s):  # (K,) ego lateral offset from the centerline at base arc length s
        w, _ = _smooth(s / s_blend)
        return lat0 + (d - lat0) * w

    base = Path(gxy, gh, gs)

    def v_target(i, s):
        return f * np.interp(s, gs, glim)

    s, v, a = rollout_along(prep, base, v_target, steps, pc.dt, cfg, lateral_of_s=lateral)
    t_roll = pc.dt * np.arange(steps + 1)
    out_t = t_roll[1:] if times is None else np.asarray(times, float)
    k = d.size
    s_out = np.stack([np.interp(out_t, t_roll, s[j]) for j in range(k)])          # (K, T)
    v_out = np.stack([np.interp(out_t, t_roll, v[j]) for j in range(k)])
    a_out = np.stack([np.interp(out_t, t_roll, a[j]) for j in range(k)])
    w, dw = _smooth(s_out / s_blend)
    lat = lat0 + (d[:, None] - lat0) * w
    dlat = (d[:, None] - lat0) * dw / s_blend
    cx, cy = np.interp(s_out, gs, gxy[:, 0]), np.interp(s_out, gs, gxy[:, 1])
    ch = np.interp(s_out, gs, gh)
    poses = np.stack([cx - lat * np.sin(ch), cy + lat * np.cos(ch), wrap_angle(ch + np.arctan(dlat))], axis=-1)
    return ProposalSet(out_t, poses, v_out, a_out, d, f)


def score_proposals(prep: PreparedScene, times: np.ndarray, poses: np.ndarray,
                    cfg: Optional[ShieldConfig] = None, reference_progress: Optional[float] = None) -> Scores:
    """Score K trajectories (poses (K, T, 3) at times (T,)) with the shield's rules, nuPlan-style:
    gates (no collision with a vehicle/VRU ahead or beside -> 0, with a static object -> 0.5; a near miss
    below the critical distance -> 0.5; drivable area; red light) x (w_p progress + w_t TTC-like margin + w_s speed limit + w_c comfort) / sum(w).
    progress = distance / reference_progress (default: the best gated candidate's distance)."""
    cfg = cfg or ShieldConfig()
    pc = cfg.proposals
    ego = prep.ego
    poses = np.asarray(poses, float)
    k, t = poses.shape[:2]
    centers = rear_axle_to_center(poses, ego.rear_axle_to_center)                  # (K, T, 3)
    corners = box_corners(centers, ego.length, ego.width)                          # (K, T, 4, 2)
    gate = np.ones(k)
    ttc = np.ones(k)
    ac, av = prep.agents_at(times)
    if ac.shape[0]:
        dist = pair_distances(centers, ego.length, ego.width, ac, prep.agent_sizes, av, cfg.hazard_distance,
                              corners)                                             # (K, N, T)
        c, s = np.cos(centers[..., 2]), np.sin(centers[..., 2])
        lon = (ac[None, :, :, 0] - centers[:, None, :, 0]) * c[:, None] + \
              (ac[None, :, :, 1] - centers[:, None, :, 1]) * s[:, None]
        not_behind = lon > -0.5 * ego.length                                     # rear-end hits are not ours
        hit = (dist <= 0.0) & not_behind
        static = prep.agent_types == AgentType.STATIC_OBJECT
        gate *= np.where(hit[:, ~static].any(axis=(1, 2)), 0.0, 1.0)
        gate *= np.where(hit[:, static].any(axis=(1, 2)), 0.5, 1.0)
        # a near miss (< critical distance) anywhere ahead/beside halves the score (soft gate)
        near_miss = (np.where(not_behind, dist, np.inf) < cfg.critical_distance).any(axis=(1, 2))
        gate *= np.where(near_miss, 0.5, 1.0)
        early = times <= 3.0
        dm = np.where(not_behind[:, :, early], dist[:, :, early], np.inf)
        dmin = dm.min(axis=(1, 2)) if dm.size else np.full(k, np.inf)
        ttc = np.clip(dmin / cfg.hazard_distance, 0.0, 1.0)
    if prep.area is not None:
        pts = corners.reshape(-1, 2)
        inside = shapely.contains_xy(prep.area, pts[:, 0], pts[:, 1])
        bad = np.zeros(pts.shape[0], bool)
        if not inside.all():
            o = np.nonzero(~inside)[0]
            bad[o] = shapely.distance(prep.area, shapely.points(pts[o])) > cfg.drivable_tolerance
        gate *= np.where(bad.reshape(k, -1).any(axis=1), 0.0, 1.0)
    speed_score = np.ones(k)
    comfort = np.ones(k)
    distance = np.zeros(k)
    dur = max(float(times[-1]), 1e-3)
    dt = np.diff(np.concatenate([[0.0], times]))
    lim_all = prep.speed_limits_at(poses[..., :2].reshape(-1, 2)).reshape(k, t)
    for j in range(k):
        m = derive_motion(prep.pose0, prep.v0, prep.a0, times, poses[j], cfg.min_step_for_curvature)
        distance[j] = m.s[-1]
        over = np.where(np.isfinite(lim_all[j]), np.maximum(m.speed - lim_all[j], 0.0), 0.0)
        speed_score[j] = max(0.0, 1.0 - float((over * dt).sum()) / (2.23 * dur))
        if any(v.detail in ("accel", "decel", "jerk", "yaw_rate") for v in bounds_violations(times, m, cfg)):
            comfort[j] = 0.0
        if prep.stop_lines.shape[0]:
            tl = traffic_light_rule(prep.pose0, times, poses[j], m.speed, prep.v0, ego.front_offset,
                                    0.5 * ego.width, prep.stop_lines, prep.light_states, prep.light_times,
                                    prep.on_route, cfg.comfort_decel, cfg.stop_line_margin)
            if any(v.level >= Level.CRITICAL for v in tl):
                gate[j] = 0.0
    if reference_progress is None:
        ok = gate > 0
        reference_progress = float(distance[ok].max()) if ok.any() else float(distance.max(initial=0.0))
    progress = np.clip(distance / max(reference_progress, 1.0), 0.0, 1.0)
    wsum = pc.weight_progress + pc.weight_ttc + pc.weight_speed_limit + pc.weight_comfort
    total = gate * (pc.weight_progress * progress + pc.weight_ttc * ttc + pc.weight_speed_limit * speed_score
                    + pc.weight_comfort * comfort) / wsum
    return Scores(total, gate, progress, ttc, speed_score, comfort, distance)


def plan_with_rules(ego: EgoSpec, map_: Optional[Map] = None, agents: Optional[Agents] = None,
                    lights: Optional[TrafficLights] = None, cfg: Optional[ShieldConfig] = None,
                    times: Optional[np.ndarray] = None, prep: Optional[PreparedScene] = None) -> RulePlan:
    """The `rules` planner: best rule-based candidate (8 s at 0.1 s unless `times` is given) and its score."""
    cfg = cfg or ShieldConfig()
    prep = prep or PreparedScene(ego, agents, lights, map_)
    cand = generate_rule_proposals(prep, cfg, times)
    sc = score_proposals(prep, cand.times, cand.poses, cfg)
    # ties (e.g. every candidate gated to 0) go to the slowest centre-lane one: the safest
    key = sc.total - 1e-6 * np.abs(cand.lateral_offsets) - (sc.total <= 0) * cand.speed_fractions
    b = int(np.argmax(key))
    return RulePlan(cand.times, cand.poses[b], cand.speeds[b], cand.accels[b], float(sc.total[b]),
                    float(cand.lateral_offsets[b]), float(cand.speed_fractions[b]), cand, sc)
