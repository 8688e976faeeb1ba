"""Rule-based proposals (route centerline and lateral offsets x IDM target speeds) and their scorer.

The PDM-Closed idea: roll out a few candidates with a lead-vehicle- and light-aware IDM, score each with the
shield's own rules (hard gates multiplied by a weighted sum, like nuPlan's CLS) and keep the best. Run with
no LLM this is the `rules` planner; the shield uses it as correction (c)."""

from __future__ import annotations

import dataclasses
import functools
import itertools
from dataclasses import dataclass

import numpy as np

from align2act.core.cache import IdentityCache
from align2act.core.frames import wrap_scalar
from align2act.core.gradient import gradient_at
from align2act.core.jit import jit
from align2act.core.polyline import interp_at
from align2act.core.types import STOPPED_SPEED

from .blockage import straddle_offsets
from .check import PreparedScene
from .config import ShieldConfig
from .geometry import (
    FAST_PROJECTION_BUDGET,
    _box_distance,
    ego_footprints,
    interpolate_polyline,
    project_to_polyline,
    unwrap,
    wrap_angle,
)
from .longitudinal import SpeedTarget, rollout_along, sample_rollout
from .motion import PathFrame, derive_motion_batch
from .rules import traffic_light_rule
from .rules.drivable_area import any_beyond
from .rules.occlusion import TOLERANCE as OCCLUDER_TOLERANCE
from .rules.traffic_light import red_crossings
from .types import AgentPredictions, EgoSpec, Level, LightState, Maneuver, Map, TrafficLights

LANE_CHANGE_SHIFT_M = 1.5  # a plan moving this far sideways changes lanes (it must say so to the shield)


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
    limits: np.ndarray | None = None   # (K, T) speed limit at each pose, when known
    route_s: np.ndarray | None = None  # (K, T) arc length along the route centerline from the ego's projection
    lateral_start: float = 0.0         # the ego's lateral offset from the route centerline now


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
    """The `rules` planner's output: best candidate over the horizon (T = 80 at 0.1 s by default).
    `candidates`: the set as it was scored (from plan_with_rules_multi: at the scored times only)."""

    times: np.ndarray
    poses: np.ndarray
    speeds: np.ndarray
    accelerations: np.ndarray
    score: float
    lateral_offset: float
    speed_fraction: float
    candidates: ProposalSet
    scores: Scores

    @property
    def lane_change(self) -> Maneuver | None:
        """CHANGE_LANE_LEFT / RIGHT when the plan moves to another lane (a pass of a blocked lane, or the way
        back), else None."""
        shift = self.lateral_offset - self.candidates.lateral_start
        if abs(shift) < LANE_CHANGE_SHIFT_M:
            return None
        return Maneuver.CHANGE_LANE_LEFT if shift > 0 else Maneuver.CHANGE_LANE_RIGHT


def _lateral_profile(s: np.ndarray, s_b: np.ndarray, lat0: float, slope0: float, d: np.ndarray):
    """Ego lateral offset from the centerline along base arc length s (R, C) or (1, C): a cubic Hermite from
    (lat0, slope0 = tan of the ego's heading error) to row r's offset d (R,) over s_b (R,), then d.
    Returns (lat, dlat/ds), each (R, C)."""
    s_b, d = np.asarray(s_b, float).reshape(-1), np.asarray(d, float).reshape(-1)
    s = np.ascontiguousarray(np.atleast_2d(s), dtype=float)
    lat = np.empty((s_b.size, s.shape[1]))
    dlat = np.empty_like(lat)
    _hermite_rows(s, s_b, float(lat0), float(slope0), d, lat, dlat)
    return lat, dlat


@jit
def _hermite_rows(s, s_b, lat0, slope0, d, lat, dlat):
    """_lateral_profile's blend for each row r (of s, or its one row shared), into lat, dlat (R, C) (a
    compiled loop: two (R, C) passes of a dozen numpy operations otherwise; also its own reference)."""
    shared = s.shape[0] == 1
    for r in range(lat.shape[0]):
        sb, dr = s_b[r], d[r]
        for c in range(lat.shape[1]):
            u = min(max(s[0 if shared else r, c] / sb, 0.0), 1.0)
            u2 = u * u
            u3 = u2 * u
            h00 = 2 * u3 - 3 * u2 + 1
            h10 = u3 - 2 * u2 + u
            dh00 = (6 * u2 - 6 * u) / sb
            dh10 = (3 * u2 - 4 * u + 1) / sb
            lat[r, c] = dr + (lat0 - dr) * h00 + slope0 * sb * h10
            dlat[r, c] = (lat0 - dr) * dh00 + slope0 * sb * dh10


def _blend_lengths(offs: np.ndarray, lat0: float, v0: float, pc, slope0: float = 0.0) -> np.ndarray:
    """(O,) distance over which each candidate offset is reached. The ego's own error from the target is taken
    out quickly (error_blend): a plan that re-anchors at the ego's drift every step and corrects it only gently
    lets the tracker's lag accumulate (the ego drifted out of the lane after right turns). Only a real change
    of offset (more than 0.5 m, to a non-zero offset) is a lateral manoeuvre, blended over offset_blend s per
    sqrt(m) of shift."""
    offs = np.ascontiguousarray(offs, dtype=float)
    out = np.empty(offs.size)
    _blend_into(offs, float(lat0), float(v0), float(slope0), float(pc.error_blend_curvature),
                float(pc.error_blend_min), float(pc.error_blend), bool(pc.pass_blocked), float(pc.offset_blend_min),
                float(pc.offset_blend), float(pc.pass_blend_min), out)
    return out


@jit
def _blend_into(offs, lat0, v0, slope0, k, err_min, err_blend, pass_blocked, man_min, man_blend, pass_min, out):
    """_blend_lengths per offset, into out (O,) (a compiled loop: a dozen numpy calls on a few offsets
    otherwise; also its reference)."""
    for i in range(offs.size):
        shift = abs(offs[i] - lat0)
        # the Hermite blend's curvature at its start is ~ |6 shift / s^2 + 4 slope0 / s|: long enough that it
        # stays under k = error_blend_curvature (the smallest s solving k s^2 - 4|slope0| s - 6 shift = 0)
        b = 4.0 * abs(slope0)
        s_feasible = (b + np.sqrt(b * b + 24.0 * k * shift)) / (2.0 * k) if k > 0 else 0.0
        s_err = max(max(err_min, v0 * err_blend), s_feasible)
        manoeuvre = offs[i] != 0.0 and shift > 0.5
        if pass_blocked:  # the way back from a passing lane is a lane change too, not an error to take out
            manoeuvre = manoeuvre or shift > 2.0
        s_man = max(man_min, v0 * man_blend * np.sqrt(shift))
        if pass_blocked and shift > 2.0:  # a whole lane over, from a crawl too: within the steering a car has
            s_man = max(s_man, pass_min)
        out[i] = max(s_man, s_err) if manoeuvre else s_err


def _base_route(prep: PreparedScene, length: float, cfg: ShieldConfig):
    """Route centerline from the ego's projection forward, sampled every 1 m (straight ahead when there is
    no route). Returns s (S,), xy (S, 2), heading (S,), limit (S,), lateral offset of the ego now."""
    grid = np.arange(0.0, length + 1.0, 1.0)
    default = cfg.proposals.default_speed_limit
    if prep.route_xy is None:
        h = prep.pose0[2]
        xy = prep.pose0[None, :2] + grid[:, None] * np.array([np.cos(h), np.sin(h)])
        return grid, xy, np.full(grid.size, h), np.full(grid.size, default), 0.0
    s0, lat0 = prep.ego_route_projection
    xy, hd = interpolate_polyline(prep.route_xy, prep.route_s, s0 + grid)
    lim = prep.speed_limits_at(xy)
    lim = np.where(np.isfinite(lim) & (lim > 0), lim, default)
    return grid, xy, unwrap(hd), lim, lat0


def curve_speed_cap(s: np.ndarray, heading: np.ndarray, lat_accel: float, yaw_rate: float, decel: float,
                    smooth_m: float = 5.0) -> np.ndarray:
    """Speed cap (S,) along a path sampled at arc lengths s (S,) with unwrapped headings (S,): at most
    sqrt(lat_accel / |curvature|) and yaw_rate / |curvature| in a curve, and before it no faster than what
    slows down to that at `decel` (v(s)^2 = min over s' >= s of v_c(s')^2 + 2 decel (s' - s)). inf on straights.
    Curvature: np.gradient of the heading over s, averaged over `smooth_m` (a centred moving mean, as
    np.convolve's "same" mode); one compiled pass (`_curve_cap`)."""
    s = np.ascontiguousarray(s, dtype=float)
    if s.size < 3:
        return np.full(s.size, np.inf)
    w = max(1, int(round(smooth_m / max(_grid_step(s), 1e-3))))
    out = np.empty(s.size)
    _curve_cap(s, np.ascontiguousarray(heading, dtype=float), float(lat_accel), float(yaw_rate), float(decel),
               w, out)
    return out


def _grid_step(s: np.ndarray) -> float:
    """np.median(np.diff(s)), without the sort where every step is the same (the base path's 1 m grid)."""
    d = s[1:] - s[:-1]
    return float(d[0]) if _all_equal(d) else float(np.median(d))


@jit
def _all_equal(d):
    """(d == d[0]).all() for a non-empty 1-D array (nan never equal, as numpy compares)."""
    for i in range(d.shape[0]):
        if not d[i] == d[0]:
            return False
    return True


@jit
def _curve_cap(s, heading, lat_accel, yaw_rate, decel, w, out):
    """curve_speed_cap into out (S,), S >= 3 (a compiled loop; this function is also its reference)."""
    n = s.size
    kappa = np.empty(n)
    uniform = True
    for i in range(1, n - 1):
        uniform &= (s[i + 1] - s[i]) == (s[1] - s[0])
    kappa[0] = abs((heading[1] - heading[0]) / (s[1] - s[0]))
    kappa[n - 1] = abs((heading[n - 1] - heading[n - 2]) / (s[n - 1] - s[n - 2]))
    for i in range(1, n - 1):     # np.gradient: central differences inside (second order where uneven)
        if uniform:
            kappa[i] = abs((heading[i + 1] - heading[i - 1]) / (2.0 * (s[1] - s[0])))
        else:
            h1, h2 = s[i] - s[i - 1], s[i + 1] - s[i]
            a, b, c = -h2 / (h1 * (h1 + h2)), (h2 - h1) / (h1 * h2), h1 / (h2 * (h1 + h2))
            kappa[i] = abs(a * heading[i - 1] + b * heading[i] + c * heading[i + 1])
    if w > 1:                     # centred moving mean, zeros beyond the ends (np.convolve "same")
        smooth = np.empty(n)
        lo_off = (w - 1) // 2
        for i in range(n):
            acc = 0.0
            for j in range(i + lo_off - w + 1, i + lo_off + 1):
                if 0 <= j < n:
                    acc += kappa[j]
            smooth[i] = acc / w
        kappa = smooth
    env = np.inf
    for i in range(n - 1, -1, -1):  # v(s)^2 = min over s' >= s of v_c(s')^2 + 2 decel (s' - s)
        if kappa[i] > 0:
            vc = min(np.sqrt(lat_accel / kappa[i]), yaw_rate / kappa[i])
            env = min(env, vc * vc + 2.0 * decel * s[i])
        out[i] = np.sqrt(max(env - 2.0 * decel * s[i], 0.0)) if env < np.inf else np.inf


def generate_rule_proposals(prep: PreparedScene, cfg: ShieldConfig | None = None,
                            times: np.ndarray | None = None) -> ProposalSet:
    """Candidates along the route centerline at lateral offsets x IDM target speeds (fractions of the limit),
    each rolled out with the lead-agent- and red-light-aware IDM (motion at dt over the horizon, all
    candidates at once), then sampled at `times` (default dt * 1..horizon/dt)."""
    return _generate(prep, [cfg or ShieldConfig()], times)[0][0]


_PER_SET_FIELDS = ("error_blend_curvature", "pass_blocked")  # a config's own, within a shared rollout
_OCCLUDER_FIELDS = ("occluder_caution", "occluder_speed", "occluder_min_length", "occluder_lateral")


_BLEND_ONLY = IdentityCache(64)


def _blend_only(a: ShieldConfig, b: ShieldConfig) -> bool:
    """a and b differ at most in how the lateral error is blended out (error_blend_curvature) and whether they
    pass blocked lanes: their candidates can then share one rollout (each candidate's row of it is computed
    independently).
    Compared field by field (building a comparison config would run its validation), once per pair of config
    objects (the pipeline asks at every step)."""
    return _BLEND_ONLY.get((a, b), lambda: _fields_blend_only(a, b))


def _fields_blend_only(a: ShieldConfig, b: ShieldConfig) -> bool:
    if a == b:
        return True
    pa, pb = a.proposals, b.proposals
    return all(getattr(a, f.name) == getattr(b, f.name) for f in dataclasses.fields(a) if f.name != "proposals") \
        and all(getattr(pa, f.name) == getattr(pb, f.name) for f in dataclasses.fields(pa)
                if f.name not in _PER_SET_FIELDS + _OCCLUDER_FIELDS)


def _same_caution(prep: PreparedScene, a: ShieldConfig, b: ShieldConfig) -> bool:
    """a and b roll out and score alike near occluders: the same occluder settings, or no occluder for the
    cautious one to be cautious of."""
    pa, pb = a.proposals, b.proposals
    if all(getattr(pa, f) == getattr(pb, f) for f in _OCCLUDER_FIELDS):
        return True
    return all(prep.occluders(c) is None for c in (a, b))


def _generate(prep: PreparedScene, cfgs: list[ShieldConfig], times: np.ndarray | None, scored_only: bool = False
              ) -> tuple[list[ProposalSet], ProposalSet, list[np.ndarray], _Placed]:
    """One ProposalSet per config (configs that differ only as `_blend_only` allows), rolled out together.
    A candidate that two sets share (the same offset reached over the same blend length: the usual case when
    the blend's curvature bound does not bind) is rolled out once. Returns the sets, the distinct candidates
    (a ProposalSet) and, per set, the rows of the distinct candidates it consists of, and the rollouts at every
    output time (_Placed). `scored_only`: the sets hold only the times the scorer reads (`_score_subset`); the
    plan's own poses are then placed from the _Placed rollouts for the chosen candidate alone."""
    cfg = cfgs[0]
    pc = cfg.proposals
    steps = int(round(pc.horizon / pc.rollout_dt))
    offs = np.asarray(pc.lateral_offsets, float)
    fracs = np.asarray(pc.speed_fractions, float)
    vmax = max(prep.v0, 1.0)
    length = vmax * pc.horizon + 0.5 * cfg.accel_max * pc.horizon ** 2 + 40.0
    length = min(length, cfg.speed_max * pc.horizon + 40.0)
    gs, gxy, gh, glim, lat0 = _base_route(prep, length, cfg)
    passing = _pass_offsets(prep, cfgs, lat0)
    offs_c = [np.concatenate([offs, passing]) if c.proposals.pass_blocked else offs for c in cfgs]  # per set
    slope0 = min(max(float(np.tan(wrap_angle(prep.pose0[2] - gh[0]))), -0.5), 0.5)   # np.clip's value
    s_blend_all = np.concatenate([_blend_lengths(o, lat0, prep.v0, c.proposals, slope0)
                                  for o, c in zip(offs_c, cfgs)])
    # the distinct groups (offset, blend length) of all sets; a candidate is a group x a speed fraction
    first = list(itertools.accumulate([o.size for o in offs_c], initial=0))
    index: dict[tuple[float, float], int] = {}
    inv = np.array([index.setdefault(key, len(index))
                    for key in zip(np.concatenate(offs_c).tolist(), s_blend_all.tolist())], np.int64)
    offs_u, s_blend = np.array(list(index), float).reshape(-1, 2).T.copy()                        # (G,)
    nf = fracs.size
    group = np.repeat(np.arange(offs_u.size), nf)
    d = np.repeat(offs_u, nf)                  # candidate -> its offset...
    f = np.tile(fracs, offs_u.size)            # ... its speed fraction
    rows = [(inv[first[i]:first[i + 1]][:, None] * nf + np.arange(nf)[None, :]).reshape(-1)
            for i in range(len(cfgs))]         # each set's candidates, in its own order (offset, then speed)
    group_lat, _ = _lateral_profile(gs[None, :], s_blend[:, None], lat0, slope0, offs_u[:, None])  # (G, S)
    base = PathFrame(gxy, gh, gs)
    vcap = curve_speed_cap(gs, gh, pc.curve_lat_accel, cfg.yaw_rate_max * pc.curve_yaw_fraction,
                           pc.curve_decel)
    target = np.minimum(glim, vcap)
    if _uniform_uncapped(glim, vcap):
        v_target = f * glim[0]
    else:  # fractions of the legal limit, never above what the curvature ahead allows
        v_target = SpeedTarget(f, gs, glim, 0.0, gs, target)
    s, v, a = rollout_along(prep, base, v_target, steps, pc.rollout_dt, cfg, group_lateral=group_lat,
                            group_of=group)
    n_out = int(round(pc.horizon / pc.dt))
    out_t = pc.dt * np.arange(1, n_out + 1) if times is None else np.asarray(times, float)
    s_out, v_out, a_out = sample_rollout(pc.rollout_dt, s, v, out_t)
    full = _Placed(out_t, s_out, v_out, a_out, np.ascontiguousarray(s_blend[group]), d, lat0, slope0, gs,
                   np.ascontiguousarray(gxy[:, 0]), np.ascontiguousarray(gxy[:, 1]), gh, glim)
    cols = _score_subset(out_t) if scored_only else slice(None)
    poses, limits = full.place(slice(None), cols)
    distinct = ProposalSet(out_t[cols], poses, v_out[:, cols], a_out[:, cols], d, f, limits, s_out[:, cols],
                           lat0)   # route_s: progress
    return [_rows(distinct, r) for r in rows], distinct, rows, full


@jit
def _uniform_uncapped(limits, cap):
    """np.all(limits == limits[0]) and not np.isfinite(cap).any(): one limit along the base path and no curve
    below it (a compiled loop; numpy's form is its reference)."""
    if not _all_equal(limits):
        return False
    for i in range(cap.shape[0]):
        if np.isfinite(cap[i]):
            return False
    return True


@dataclass(frozen=True)
class _Placed:
    """The distinct candidates' rollouts at the output times (times (T,), s, speeds, accels (K, T)) and what
    places them in the plane: each one's blend length and offset (K,), the ego's offset and slope now, and the
    base path's knots. `place` computes poses (and the speed limit where they are) for some of them."""

    times: np.ndarray
    s: np.ndarray
    speeds: np.ndarray
    accels: np.ndarray
    s_blend: np.ndarray
    offsets: np.ndarray
    lat0: float
    slope0: float
    gs: np.ndarray
    gx: np.ndarray
    gy: np.ndarray
    gh: np.ndarray
    glim: np.ndarray

    def place(self, rows, cols) -> tuple[np.ndarray, np.ndarray]:
        """Poses (R, C, 3) and speed limits (R, C) of candidates `rows` at time columns `cols`."""
        s = np.ascontiguousarray(self.s[rows][:, cols])
        lat, dlat = _lateral_profile(s, self.s_blend[rows][:, None], self.lat0, self.slope0,
                                     self.offsets[rows][:, None])
        poses, limits = np.empty(s.shape + (3,)), np.empty(s.shape)
        _poses_along(s, self.gs, self.gx, self.gy, self.gh, self.glim, lat, dlat, poses, limits)
        return poses, limits


@jit
def _poses_along(s, gs, gx, gy, gh, glim, lat, dlat, poses, limits):
    """The candidates' poses (K, T, 3) at arc lengths s (K, T) along the base path (gs, gx, gy, gh: its knots)
    at lateral offsets lat with slopes dlat (heading = the path's + atan(slope), wrapped as
    frames.wrap_angle), and the speed limit glim there (np.interp's values; a compiled loop: five
    interpolations and a dozen (K, T) numpy steps otherwise; also its reference)."""
    for k in range(s.shape[0]):
        for t in range(s.shape[1]):
            x = s[k, t]
            j = np.searchsorted(gs, x, side="right") - 1
            cx, cy = interp_at(x, gs, gx, j), interp_at(x, gs, gy, j)
            ch = interp_at(x, gs, gh, j)
            limits[k, t] = interp_at(x, gs, glim, j)
            w = lat[k, t]
            poses[k, t, 0] = cx - w * np.sin(ch)
            poses[k, t, 1] = cy + w * np.cos(ch)
            poses[k, t, 2] = wrap_scalar(ch + np.arctan(dlat[k, t]))


def _rows(p: ProposalSet, r: np.ndarray) -> ProposalSet:
    if r.size == p.poses.shape[0] and np.array_equal(r, np.arange(r.size)):
        return p   # the set is every distinct candidate, in order (no pass, or both sets pass alike)
    return ProposalSet(p.times, p.poses[r], p.speeds[r], p.accels[r], p.lateral_offsets[r], p.speed_fractions[r],
                       p.limits[r], p.route_s[r], p.lateral_start)


def pass_offsets(prep: PreparedScene, cfg: ShieldConfig) -> np.ndarray:
    """The offsets from the route centreline (+ left) at which `cfg`'s rule proposals pass the blockage of this
    step (a parallel lane's, or inside the ego's lane); empty when the lane is not blocked or `cfg` does not
    pass."""
    return _pass_offsets(prep, [cfg])


def _pass_offsets(prep: PreparedScene, cfgs: list[ShieldConfig], lat0: float = 0.0) -> np.ndarray:
    """When a config passes blocked lanes and the ego's lane is blocked: the parallel lanes' offsets, or, where
    there is none, the offsets that pass inside the ego's lane (blockage.straddle_offsets; `lat0`, the ego's
    offset now, keeps the ego from turning back towards the blocker when it is already further out); else
    none."""
    passing = [c for c in cfgs if c.proposals.pass_blocked]
    blocked = prep.blockage(passing[0]) if passing else None
    if blocked is None:
        return np.zeros(0)
    if prep.lane_change_offsets:
        return np.asarray(prep.lane_change_offsets, float)
    c = passing[0]
    offs = straddle_offsets(blocked, prep.lane_edges, 0.5 * prep.ego.width, c.proposals.straddle_margin,
                            c.proposals.pass_gap, c.parallel_min_lateral_gap, lat0)
    return np.asarray([o for o in offs if np.abs(np.asarray(c.proposals.lateral_offsets) - o).min() > 0.1], float)


def _drivable_gate(prep: PreparedScene, corners: np.ndarray, tol: float) -> np.ndarray:
    """(K,) 1 where no footprint corner (K, T, 4, 2) is more than `tol` outside the drivable area, else 0."""
    return np.where(any_beyond(prep.area, corners.reshape(corners.shape[0], -1, 2), tol), 0.0, 1.0)


@jit
def _stopped_at(centres, valid, times, uniform, n, t, stopped_speed):
    """Whether agent n is stopped at time index t: its predicted centre (N, T, 3) moves at most stopped_speed
    (speed by np.gradient's differences over the times, second order inside, first at the ends; `uniform`: the
    times are equally spaced, for which numpy takes central differences)."""
    if times.size < 2 or not valid[n, t]:
        return False
    return np.hypot(gradient_at(centres[n, :, 0], times, t, uniform),
                    gradient_at(centres[n, :, 1], times, t, uniform)) <= stopped_speed


@jit
def _agent_terms(centers, corners, cos_e, sin_e, ego_length, ego_width, ac, agent_corners, cos_a, sin_a, av,
                 sizes, static, vru, stopped_speed, cutoff, critical, margin, times, uniform, early, ttc_threshold,
                 out):
    """The agent terms of score_proposals for each candidate k, into out (K, 4) bool: an at-fault hit of a
    vehicle or VRU, of a static object, a near miss, a TTC below the threshold within the first `early` times.

    Per (candidate, agent, time) one pass, no (K, N, T) arrays (a compiled loop; this function is also its
    reference). Footprint distance as shield.rules.pair_distances (exact box distance where the bounding
    circles are closer than `cutoff`, else that lower bound); at fault: the agent not behind the ego's centre
    (rear-end hits are not ours), or stopped (nuPlan's stopped-track collision: the centre of a long truck
    beside the ego can be behind the ego's); a near miss: closer than `critical` to an agent ahead in the
    ego's path (its lateral half extent, for its heading relative to the ego's, overlaps the ego's half width
    plus `margin`: a car in the next lane is not in the path), or to a pedestrian/cyclist not behind; TTC:
    the gap to an agent in the path over its closing rate."""
    k_n, t_n = centers.shape[0], centers.shape[1]
    n_n = ac.shape[0]
    hl_e, hw_e = 0.5 * ego_length, 0.5 * ego_width
    r_ego = 0.5 * np.hypot(ego_length, ego_width)
    for k in range(k_n):
        for n in range(n_n):
            hl_a, hw_a = 0.5 * sizes[n, 0], 0.5 * sizes[n, 1]
            r_ag = 0.5 * np.hypot(sizes[n, 0], sizes[n, 1])
            prev = np.inf
            for t in range(t_n):
                cx, cy, ax, ay = centers[k, t, 0], centers[k, t, 1], ac[n, t, 0], ac[n, t, 1]
                c, s = cos_e[k, t], sin_e[k, t]
                rx, ry = ax - cx, ay - cy
                if not av[n, t]:
                    d = np.inf
                else:
                    lb = np.sqrt(rx * rx + ry * ry) - r_ego - r_ag
                    if lb < cutoff:
                        d = _box_distance(corners[k, t], cx, cy, c, s, hl_e, hw_e, agent_corners[n, t], ax, ay,
                                          cos_a[n, t], sin_a[n, t], hl_a, hw_a)
                    else:
                        d = max(lb, 0.0)
                lon = rx * c + ry * s
                not_behind = lon > -hl_e
                in_path = False
                if lon > hl_e:
                    dh = ac[n, t, 2] - centers[k, t, 2]
                    ext = 0.5 * (sizes[n, 0] * abs(np.sin(dh)) + sizes[n, 1] * abs(np.cos(dh)))
                    in_path = abs(ry * c - rx * s) < hw_e + ext + margin
                if d <= 0.0 and (not_behind or _stopped_at(ac, av, times, uniform, n, t, stopped_speed)):
                    out[k, 1 if static[n] else 0] = True
                if d < critical and (in_path or (vru[n] and not_behind)):
                    out[k, 2] = True
                if 1 <= t < early and in_path and d < np.inf:
                    closing = -(d - prev) / (times[t] - times[t - 1])
                    if closing > 1e-3 and d / closing < ttc_threshold:
                        out[k, 3] = True
                prev = d


def score_proposals(prep: PreparedScene, times: np.ndarray, poses: np.ndarray,
                    cfg: ShieldConfig | None = None, reference_progress: float | None = None,
                    limits: np.ndarray | None = None, progress: np.ndarray | None = None,
                    route_s: np.ndarray | None = None) -> Scores:
    """Score K trajectories (poses (K, T, 3) at times (T,)) with the shield's rules, nuPlan-style, all at once:
    gates (an at-fault collision — the agent not behind the ego, or stopped — with a vehicle/VRU -> 0, with a
    static object -> 0.5; closer than the critical distance to an agent ahead in the ego's path, or to a
    pedestrian or cyclist not behind -> 0.5; drivable area; red light) x (w_p progress + w_t TTC + w_s speed
    limit + w_c comfort) / sum(w).
    TTC: 1 unless, within the first 3 s, the gap to an agent ahead in the path over its closing rate falls below
    ttc_threshold (nuPlan's TTC bound). progress = distance / reference_progress (default: the best gated
    candidate's distance), where distance is the progress along the route centerline (as nuPlan measures it:
    an offset path on the outside of a curve is longer but gains nothing), `progress` (K,) when known, else the
    final poses projected on the route (arc length travelled without a route).
    limits: optional (K, T) speed limit at each pose (else looked up on the route). Several candidate sets
    scored in one call, each relative to its own best: `reference_progress=1.0`, then `_combine` per set (as
    plan_with_rules_multi does). With `cfg.proposals.occluder_caution`, a candidate
    faster than the occluders' cap (shield.rules.occlusion) is gated to 0.5 like a near miss; route_s (K, T):
    each pose's arc length along the route when known (else projected)."""
    cfg = cfg or ShieldConfig()
    pc = cfg.proposals
    ego = prep.ego
    poses = np.asarray(poses, float)
    times = np.asarray(times, float)
    k, t = poses.shape[:2]
    centers, corners, cos_e, sin_e = ego_footprints(poses, ego.rear_axle_to_center, ego.length, ego.width)
    gate = np.ones(k)
    ttc = np.ones(k)
    ac, av = prep.agents_at(times)
    dt, early, uniform = _time_terms(times.tobytes())
    if ac.shape[0]:
        terms = np.zeros((k, 4), np.bool_)
        agent_corners, cos_a, sin_a = prep.agent_footprints(times)
        _agent_terms(centers, corners, cos_e, sin_e, ego.length, ego.width,
                     ac, agent_corners, cos_a, sin_a, av, prep.agent_sizes, prep.agent_static, prep.agent_vru,
                     STOPPED_SPEED, cfg.hazard_distance, cfg.critical_distance, pc.corridor_margin, times, uniform,
                     early, pc.ttc_threshold, terms)
        _apply_terms(terms, gate, ttc)
    if prep.area is not None:
        gate *= _drivable_gate(prep, corners, cfg.drivable_tolerance)
    m = derive_motion_batch(prep.pose0, prep.v0, prep.a0, times, poses, cfg.min_step_for_curvature)
    if progress is not None:
        distance = np.asarray(progress, float).reshape(k)
    elif prep.route_xy is not None:
        s_end, _, _ = project_to_polyline(poses[:, -1, :2], prep.route_xy, prep.route_s, budget=FAST_PROJECTION_BUDGET)
        s_now, _, _ = project_to_polyline(prep.pose0[None, :2], prep.route_xy, prep.route_s,
                                          budget=FAST_PROJECTION_BUDGET)
        distance = s_end - s_now[0]
    else:
        distance = m.s[:, -1].copy()
    dur = max(float(times[-1]), 1e-3)
    lim = limits if limits is not None else \
        prep.speed_limits_at(poses[..., :2].reshape(-1, 2)).reshape(k, t)
    if t <= 128:
        speed_score = np.empty(k)
        _speed_scores(np.ascontiguousarray(m.speed), np.ascontiguousarray(lim, dtype=float), dt, 2.23 * dur,
                      speed_score)
    else:  # numpy's pairwise sum splits longer rows into blocks: its own form
        speed_score = _speed_scores_reference(m.speed, lim, dt, 2.23 * dur)
    kb = 1.0 + cfg.kinematic_bound_slack
    comfort = np.empty(k)
    _comfort(m.accel, m.jerk, m.yaw_rate, cfg.accel_max * kb, -cfg.accel_min * kb, cfg.jerk_max * kb,
             cfg.yaw_rate_max * kb, comfort)
    caps = prep.occluders(cfg)
    if caps is not None:
        rs = route_s if route_s is not None else prep.route_progress(poses[..., :2])
        gate *= np.where((m.speed > caps.cap(rs) + OCCLUDER_TOLERANCE).any(axis=1), 0.5, 1.0)
    if prep.lights_matter:      # no on-route line is ever red or yellow: nothing to cross
        gate *= np.where(red_crossings(prep.pose0, times, poses, ego.front_offset, 0.5 * ego.width,
                                       prep.stop_lines, prep.light_states, prep.light_times, prep.on_route),
                         0.0, 1.0)
        if (prep.light_states == int(LightState.YELLOW)).any():      # rare: the exact rule, per candidate
            for j in np.nonzero(gate > 0)[0]:
                tl = traffic_light_rule(prep.pose0, times, poses[j], m.speed[j], prep.v0, ego.front_offset,
                                        0.5 * ego.width, prep.stop_lines, prep.light_states, prep.light_times,
                                        prep.on_route, cfg.comfort_decel, cfg.stop_line_margin)
                if any(v.level >= Level.CRITICAL for v in tl):
                    gate[j] = 0.0
    if reference_progress is not None:
        ref = max(reference_progress, 1.0)
    else:
        ref = max(_reference(distance, gate > 0), 1.0)
    return _combine(pc, gate, ttc, speed_score, comfort, distance, ref)


@jit
def _apply_terms(terms, gate, ttc):
    """The agent terms (K, 4) into the gate (x 0 at fault with a vehicle or VRU, x 0.5 with a static object,
    x 0.5 near miss, in that order) and TTC (0 or 1)."""
    for k in range(terms.shape[0]):
        g = gate[k] * (0.0 if terms[k, 0] else 1.0)
        g = g * (0.5 if terms[k, 1] else 1.0)
        gate[k] = g * (0.5 if terms[k, 2] else 1.0)
        ttc[k] = 0.0 if terms[k, 3] else 1.0


@jit
def _pairwise_row(x, n):
    """numpy's pairwise sum of x[:n] (n <= 128: eight running sums, then the rest in order) — what
    ndarray.sum(axis=-1) does for each row of a C-contiguous array, to the bit."""
    if n < 8:
        r = -0.0 if n else 0.0
        for i in range(n):
            r += x[i]
        return r
    r0, r1, r2, r3, r4, r5, r6, r7 = x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7]
    i = 8
    while i < n - n % 8:
        r0 += x[i]
        r1 += x[i + 1]
        r2 += x[i + 2]
        r3 += x[i + 3]
        r4 += x[i + 4]
        r5 += x[i + 5]
        r6 += x[i + 6]
        r7 += x[i + 7]
        i += 8
    r = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        r += x[i]
        i += 1
    return r


@jit
def _speed_scores(speed, lim, dt, scale, out):
    """out (K,) = max(0, 1 - sum_t(over * dt) / scale), over = max(speed - lim, 0) where the limit is known
    (nan kept, as np.maximum does) — `_speed_scores_reference` in one compiled pass, numpy's summation order
    kept (rows of at most 128 times)."""
    t_n = speed.shape[1]
    row = np.empty(t_n)
    for k in range(speed.shape[0]):
        for t in range(t_n):
            if np.isfinite(lim[k, t]):
                x = speed[k, t] - lim[k, t]
                row[t] = (x if x >= 0.0 or x != x else 0.0) * dt[t]
            else:
                row[t] = 0.0 * dt[t]
        y = 1.0 - (0.0 + _pairwise_row(row, t_n)) / scale   # numpy's add.reduce starts from its identity
        out[k] = 0.0 if 0.0 >= y else y


def _speed_scores_reference(speed, lim, dt, scale):
    over = np.where(np.isfinite(lim), np.maximum(speed - lim, 0.0), 0.0)
    return np.maximum(0.0, 1.0 - (over * dt).sum(axis=1) / scale)


@functools.lru_cache(maxsize=16)
def _time_terms(key: bytes):
    """For the score times (T,) (as bytes: the cache key): the steps' durations (T,) from t = 0, how many times
    lie within the first 3 s (TTC's window; 0 when fewer than 2), and whether they are equally spaced (as
    np.gradient sees it, for the stopped-agent test)."""
    times = np.frombuffer(key, dtype=np.float64)
    dt = np.diff(np.concatenate([[0.0], times]))
    dt.flags.writeable = False
    early = int(np.count_nonzero(times <= 3.0 + 1e-9))
    uniform = times.size < 2 or bool((np.diff(times) == times[1] - times[0]).all())
    return dt, early if early >= 2 else 0, uniform


@jit
def _comfort(accel, jerk, yaw_rate, accel_max, decel_max, jerk_max, yaw_rate_max, out):
    """out (K,): 0 where a candidate's acceleration, deceleration, |jerk| or |yaw rate| exceeds its bound
    (nan: no finding), else 1 (a compiled loop; also its reference)."""
    for k in range(accel.shape[0]):
        bad = False
        for t in range(accel.shape[1]):
            bad |= accel[k, t] > accel_max or -accel[k, t] > decel_max or abs(jerk[k, t]) > jerk_max or \
                abs(yaw_rate[k, t]) > yaw_rate_max
        out[k] = 0.0 if bad else 1.0


def _combine(pc, gate, ttc, speed_score, comfort, distance, ref) -> Scores:
    """Scores from the terms: gates x the weighted mean of progress (distance / ref, clipped), TTC, speed
    limit and comfort."""
    k = gate.shape[0]
    total, progress = np.empty(k), np.empty(k)
    wsum = pc.weight_progress + pc.weight_ttc + pc.weight_speed_limit + pc.weight_comfort
    _combine_into(np.ascontiguousarray(gate, float), np.ascontiguousarray(ttc, float),
                  np.ascontiguousarray(speed_score, float), np.ascontiguousarray(comfort, float),
                  np.ascontiguousarray(distance, float), float(ref), float(pc.weight_progress), float(pc.weight_ttc),
                  float(pc.weight_speed_limit), float(pc.weight_comfort), float(wsum), total, progress)
    return Scores(total, gate, progress, ttc, speed_score, comfort, distance)


@jit
def _combine_into(gate, ttc, speed_score, comfort, distance, ref, wp, wt, ws, wc, wsum, total, progress):
    """_combine's arithmetic per candidate, in numpy's order (a compiled loop: ~10 array calls per scoring
    otherwise): progress = distance / ref clipped to [0, 1] (nan kept, as np.minimum / np.maximum do)."""
    for k in range(gate.shape[0]):
        p = distance[k] / ref
        if p < 0.0:
            p = 0.0
        if p > 1.0:
            p = 1.0
        progress[k] = p
        total[k] = gate[k] * (wp * p + wt * ttc[k] + ws * speed_score[k] + wc * comfort[k]) / wsum


def _reference(distance: np.ndarray, ok: np.ndarray) -> float:
    """The best progress among the candidates `ok` (all of them, and at least 0, when none is)."""
    return _reference_of(np.ascontiguousarray(distance, float), np.ascontiguousarray(ok, np.bool_))


@jit
def _reference_of(distance, ok):
    """float(distance[ok].max()) if ok.any() else float(distance.max(initial=0.0)), nan as numpy's max (a
    compiled loop; numpy's form is its reference)."""
    n_ok, best, nan = 0, -np.inf, False
    for k in range(distance.shape[0]):
        if ok[k]:
            n_ok += 1
            d = distance[k]
            if d != d:
                nan = True
            elif d > best:
                best = d
    if n_ok == 0:
        best = 0.0
        for k in range(distance.shape[0]):
            d = distance[k]
            if d != d:
                nan = True
            elif d > best:
                best = d
    return np.nan if nan else best


def plan_with_rules(ego: EgoSpec, map_: Map | None = None, agents: AgentPredictions | None = None,
                    lights: TrafficLights | None = None, cfg: ShieldConfig | None = None,
                    times: np.ndarray | None = None, prep: PreparedScene | None = None) -> RulePlan:
    """The `rules` planner: best rule-based candidate (8 s at 0.1 s unless `times` is given) and its score."""
    cfg = cfg or ShieldConfig()
    prep = prep or PreparedScene(ego, agents, lights, map_)
    return _best(prep, generate_rule_proposals(prep, cfg, times), cfg)


def plan_with_rules_multi(prep: PreparedScene, cfgs: list[ShieldConfig],
                          times: np.ndarray | None = None) -> list[RulePlan]:
    """plan_with_rules(..., cfg, times, prep) for each of `cfgs`, the same plans; configs that differ only in
    error_blend_curvature share one rollout (the pipeline runs the rule proposals behind the MPC and the
    `rules` plan beside them at every step)."""
    out: list[RulePlan | None] = [None] * len(cfgs)
    todo = list(range(len(cfgs)))
    while todo:
        batch = [i for i in todo if _blend_only(cfgs[todo[0]], cfgs[i]) and _same_caution(prep, cfgs[todo[0]], cfgs[i])]
        # the candidates at the scored times only (half of the plan grid's); each plan's own poses placed after
        sets, distinct, rows, full = _generate(prep, [cfgs[i] for i in batch], times, scored_only=True)
        # the scorer's terms do not depend on the blend either: the distinct candidates are scored once, and
        # each set's progress is then taken relative to its own best (as if it were scored alone)
        sc = score_proposals(prep, distinct.times, distinct.poses, cfgs[batch[0]], limits=distinct.limits,
                             progress=distinct.route_s[:, -1], route_s=distinct.route_s, reference_progress=1.0)
        placed: dict[int, np.ndarray] = {}      # the sets often choose the same candidate: placed once
        for i, cand, r in zip(batch, sets, rows):
            part = _combine(cfgs[batch[0]].proposals, sc.gate[r], sc.ttc[r], sc.speed_limit[r], sc.comfort[r],
                            sc.distance[r], max(_reference(sc.distance[r], sc.gate[r] > 0), 1.0))
            b = _best_index(cand, cfgs[i], part)
            k = int(r[b])
            poses = placed[k].copy() if k in placed else full.place(slice(k, k + 1), slice(None))[0][0]
            placed.setdefault(k, poses)
            out[i] = RulePlan(full.times, poses, full.speeds[k], full.accels[k], float(part.total[b]),
                              float(cand.lateral_offsets[b]), float(cand.speed_fractions[b]), cand, part)
        todo = [i for i in todo if i not in batch]
    return out


def _score_subset(times: np.ndarray) -> np.ndarray:
    # scored at 0.2 s (every other pose at the default 0.1 s): the candidates are smooth rollouts, and the
    # scorer's cost is proportional to the samples
    return _subset_of(times.size)


@functools.lru_cache(maxsize=8)
def _subset_of(n: int) -> np.ndarray:
    idx = np.arange(n - 1, -1, -2)[::-1].copy() if n > 40 else np.arange(n)
    idx.flags.writeable = False
    return idx


def _best_index(cand: ProposalSet, cfg: ShieldConfig, sc: Scores) -> int:
    # ties (e.g. every candidate gated to 0) go to the slowest centre-lane one: the safest
    # an offset from the centerline must earn its place: it wins only by more than center_preference
    return int(_best_of(np.ascontiguousarray(sc.total, float), np.ascontiguousarray(cand.lateral_offsets, float),
                        np.ascontiguousarray(cand.speed_fractions, float), float(cfg.proposals.center_preference)))


@jit
def _best_of(total, lateral, fractions, center_preference):
    """np.argmax(total - center_preference * |lateral| - (total <= 0) * fractions): the first maximum, or the
    first nan (a compiled loop; numpy's form is its reference)."""
    best_i, best = 0, 0.0
    for k in range(total.shape[0]):
        v = total[k] - center_preference * abs(lateral[k]) - (1.0 if total[k] <= 0 else 0.0) * fractions[k]
        if v != v:
            return k
        if k == 0 or v > best:
            best_i, best = k, v
    return best_i


def _best(prep: PreparedScene, cand: ProposalSet, cfg: ShieldConfig, sc: Scores | None = None) -> RulePlan:
    if sc is None:
        sub = _score_subset(cand.times)
        sc = score_proposals(prep, cand.times[sub], cand.poses[:, sub], cfg,
                             limits=None if cand.limits is None else cand.limits[:, sub],
                             progress=None if cand.route_s is None else cand.route_s[:, -1])
    b = _best_index(cand, cfg, sc)
    return RulePlan(cand.times, cand.poses[b], cand.speeds[b], cand.accels[b], float(sc.total[b]),
                    float(cand.lateral_offsets[b]), float(cand.speed_fractions[b]), cand, sc)
