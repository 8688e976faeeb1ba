"""The shield: check a proposal with every rule, correct it least-intervention-first, never raise."""

from __future__ import annotations

import math

import numpy as np

from .check import CheckResult, PreparedScene, check_trajectory
from .config import ShieldConfig, load_config
from .corrections import emergency_stop, pull_back, retime
from .geometry import FAST_PROJECTION_BUDGET, project_to_polyline
from .motion import derive_motion
from .proposals import plan_with_rules, score_proposals
from .rules.kinematics import reach_violation, structure_violations
from .types import (
    AgentPredictions,
    CandidateTrajectory,
    EgoSpec,
    InterventionLevel,
    Level,
    Maneuver,
    Map,
    ShieldResult,
    TrafficLights,
)

_DEFAULT_TIMES = 0.1 * np.arange(1, 81)


def _summary(violations: list, limit: int = 2) -> str:
    # a finding's time is a Python float: math.isfinite, not numpy's scalar call (the summary runs at every step)
    order = sorted(violations, key=lambda v: (-int(v.level), v.time if math.isfinite(v.time) else 1e9))
    parts = []
    for v in order[:limit]:
        who = f" agent {v.agent_id}" if v.agent_id >= 0 else ""
        when = f" at {v.time:.1f}s" if math.isfinite(v.time) else ""
        tag = ((", parallel traffic" if v.rule == "collision" else "") + ", advisory") if v.advisory else ""
        parts.append(f"{v.rule} {v.level.name.lower()}{who} ({v.detail.split(' ')[0]}{tag}){when}")
    more = f" +{len(order) - limit} more" if len(order) > limit else ""
    return "; ".join(parts) + more


def _reachable(prep: PreparedScene, times: np.ndarray, poses, cfg: ShieldConfig) -> bool:
    """Can the car get to the first pose from its current state? Tested on every trajectory the shield might
    return, whatever the rule switches say: an unreachable plan is not a plan (the MPC and the tracker would
    jump or refuse), so no amount of safety elsewhere makes it one."""
    if poses is None:
        return False
    return not reach_violation(prep.pose0, prep.v0, prep.a0, float(times[0]), np.asarray(poses, float)[0],
                               cfg.accel_min, cfg.accel_max, cfg.max_curvature, cfg.yaw_rate_max,
                               cfg.reach_tolerance, cfg.reach_heading_tolerance)


class Shield:
    """Shield(config).check_and_correct(ego, proposal, agents, lights, map_) -> ShieldResult."""

    def __init__(self, config: ShieldConfig | None = None):
        self.cfg = config if config is not None else load_config()

    def check(self, ego: EgoSpec, proposal: CandidateTrajectory, agents: AgentPredictions | None = None,
              lights: TrafficLights | None = None, map_: Map | None = None) -> CheckResult:
        """Rules only (no correction). Raises only on an unusable scene; see check_and_correct."""
        prep = PreparedScene(ego, agents, lights, map_)
        return check_trajectory(prep, proposal.times, proposal.poses, proposal.maneuver, self.cfg)

    def check_and_correct(self, ego: EgoSpec, proposal: CandidateTrajectory, agents: AgentPredictions | None = None,
                          lights: TrafficLights | None = None, map_: Map | None = None,
                          prep: PreparedScene | None = None) -> ShieldResult:
        """prep: the same scene already in array form (a caller that scores other trajectories of this step
        shares its caches with the shield), else built here."""
        try:
            return self._run(ego, proposal, agents, lights, map_, prep)
        except Exception as exc:  # the planner must always get a trajectory: last-resort stop, say why
            error = f"{type(exc).__name__}: {exc}"
            result = self._last_resort(ego, proposal, f"internal error: {error}")
            result.errors.append(error)
            return result

    # ----------------------------------------------------------------------------------------------

    def _run(self, ego, proposal, agents, lights, map_, prep=None) -> ShieldResult:
        cfg = self.cfg
        maneuver = Maneuver.parse(proposal.maneuver)
        pose0 = np.asarray(ego.pose, float).reshape(-1)
        if pose0.shape != (3,) or not np.isfinite(pose0).all() or \
                not (math.isfinite(ego.speed) and math.isfinite(ego.acceleration)):
            return self._last_resort(ego, proposal, f"invalid ego state: pose {pose0}, speed {ego.speed!r}")
        notes = []
        sizes = np.asarray(agents.sizes, float) if agents is not None else np.zeros((0, 2))
        if sizes.size and ((sizes < 0) | ~np.isfinite(sizes)).any():
            notes.append("agent sizes < 0 or non-finite taken as |size| / ignored")
        prep = prep if prep is not None else PreparedScene(ego, agents, lights, map_)
        structural = structure_violations(proposal.times, proposal.poses, cfg.pose_counts, cfg.max_horizon)
        if structural:
            times = _DEFAULT_TIMES
            before = CheckResult(structural, None, None, [])
            usable = False
        else:
            times = np.asarray(proposal.times, float)
            before = check_trajectory(prep, times, proposal.poses, maneuver, cfg)
            usable = True
        # an input whose first pose is out of reach is never returned: only its corrections (re-timed or pulled
        # back from the current state, each checked for reach), the rule proposal or a stop
        reach_in = usable and _reachable(prep, times, proposal.poses, cfg)
        if reach_in and before.passes:
            poses = np.asarray(proposal.poses, float)
            hz = [v for v in before.violations]
            why = f"no change; hazards noted: {_summary(hz)}" if hz else "no change; all rules pass"
            return self._result(prep, times, poses, InterventionLevel.NONE, before, before, [],
                                f"5. Shield: {why}.", "passes")

        tried = []  # (level, description, poses, check, reachable)
        interventions = []

        def consider(level, desc, poses, own_maneuver=None):
            res = check_trajectory(prep, times, poses, own_maneuver or maneuver, cfg)
            reach = _reachable(prep, times, poses, cfg)
            tried.append((level, desc, poses, res, reach))
            interventions.append(f"{level.name.lower()}: {desc} -> "
                                 f"{'ok' if res.passes and reach else _summary(res.blocking, 1) or 'out of reach'}")
            return res.passes and reach

        sw = cfg.corrections
        poses_in = np.asarray(proposal.poses, float) if usable else None
        done = False
        # a path fault (outside the area, across a lane line, too curved) must not be "fixed" by driving so
        # slowly that it falls beyond the horizon: re-timing alone is skipped then
        path_fault = any(v.rule in ("drivable_area", "lane_boundary") or v.detail in
                         ("curvature", "first_pose_lateral", "first_pose_heading") for v in before.blocking)
        if usable and sw.retime and not path_fault:
            for f, p in retime(prep, times, poses_in, before.motion, cfg):
                if consider(InterventionLevel.RETIME, f"re-timed path (speed x{f:.2f}, stop for lines/agents)", p):
                    done = True
                    break
        # pulling back to the centerline helps a path that leaves it (path faults, agents beside the path, a
        # proposal drifting off the route); for a longitudinal problem on the centerline it is the same path
        off_route = usable and prep.route_xy is not None and (path_fault or any(
            v.rule == "collision" and v.detail in ("left", "right") for v in before.blocking) or
            np.abs(project_to_polyline(poses_in[:, :2], prep.route_xy, prep.route_s,
                                        budget=FAST_PROJECTION_BUDGET)[1]).max() > 0.5)
        if not done and off_route and sw.pull_back:
            p = pull_back(prep, times, before.motion)
            if consider(InterventionLevel.PULL_BACK, "pulled back to the route centerline", p):
                done = True
            elif sw.retime:
                m = derive_motion(prep.pose0, prep.v0, prep.a0, times, p, cfg.min_step_for_curvature)
                for f, q in retime(prep, times, p, m, cfg):
                    if consider(InterventionLevel.PULL_BACK, f"pulled back + re-timed (x{f:.2f})", q):
                        done = True
                        break
        if not done and sw.replace:
            plan = plan_with_rules(ego, map_, agents, lights, cfg, times=times, prep=prep)
            desc = (f"replaced by rule proposal (offset {plan.lateral_offset:+.1f} m, "
                    f"{plan.speed_fraction:.0%} of limit, score {plan.score:.2f})")
            # a rule proposal that passes a blocked lane is checked as the lane change it is
            if consider(InterventionLevel.REPLACE, desc, plan.poses, plan.lane_change):
                done = True
        # (d) stopping is for safety: only when every option so far (the input too) keeps a critical or
        # collision finding. For soft findings alone (a speed-limit or kinematic-bound hazard) a stop fixes
        # nothing the MPC does not, and costs all progress: the least severe option is kept instead.
        # Only what can be driven counts: an option out of reach is no option, however few findings it has.
        least = min([r for *_, r, ok in tried if ok] + ([before] if reach_in else []), key=lambda r: r.severity_key,
                    default=None)
        unsafe = least is None or least.count(Level.COLLISION, True) + least.count(Level.CRITICAL, True) > 0
        # an unreachable input's path starts where the car cannot go: stop along the route or straight ahead
        stop_along = poses_in if reach_in else None
        if not done and sw.emergency and unsafe:
            p = emergency_stop(prep, times, stop_along, cfg)
            done = consider(InterventionLevel.EMERGENCY, f"comfortable stop ({cfg.emergency_decel:.1f} m/s2)", p)
            if not done:
                if tried[-1][3].count(Level.COLLISION, blocking_only=True):
                    done = consider(InterventionLevel.EMERGENCY,
                             f"hard stop ({cfg.hard_emergency_decel:.1f} m/s2): collision otherwise certain",
                             emergency_stop(prep, times, stop_along, cfg, hard=True))
        if not tried and not (usable and (sw.retime or sw.pull_back or sw.replace or sw.emergency)):
            return self._last_resort(ego, proposal, "every correction is switched off", prep=prep)
        if done:
            level, desc, poses, after, _ = tried[-1]
            reason = "corrected"
        else:
            # nothing fully clean: the least severe reachable option (the input too, if usable and reachable),
            # least intervention on ties
            options = [o[:4] for o in tried if o[4]]
            if reach_in:
                # never trade up: an option may not have more collision findings, nor more critical-or-worse
                # ones, than the proposal itself (which always qualifies)
                def grave(r):
                    return (r.count(Level.COLLISION, True),
                            r.count(Level.COLLISION, True) + r.count(Level.CRITICAL, True))
                g_in = grave(before)
                options = [o for o in options if all(a <= b for a, b in zip(grave(o[3]), g_in))]
                options.append((InterventionLevel.NONE, "kept the proposal", poses_in, before))
            if not options:
                return self._last_resort(ego, proposal, "no correction can be reached from the current state",
                                         prep=prep)
            level, desc, poses, after = min(options, key=lambda o: (o[3].severity_key, int(o[0])))
            reason = "no correction removed every violation; kept the least severe"
        why = _summary(before.blocking or before.violations)
        tail = "" if done else " (still: " + _summary(after.blocking, 1) + ")"
        chain = f"5. Shield: {level.name.lower().replace('_', ' ')} — {why}; {desc}{tail}."
        if notes:
            reason += "; " + "; ".join(notes)
        return self._result(prep, times, poses, level, before, after, interventions, chain, reason)

    def _result(self, prep, times, poses, level, before, after, interventions, chain, reason) -> ShieldResult:
        # `after` is the check of these poses: its motion is theirs (derived as below) unless it was unusable
        m = after.motion if after.motion is not None else \
            derive_motion(prep.pose0, prep.v0, prep.a0, times, poses, self.cfg.min_step_for_curvature)
        cfg = self.cfg
        return ShieldResult(times, poses, m.speed, level, before.violations, after.violations, interventions,
                            chain, reason, [],
                            lambda: score_proposals(prep, times, poses[None], cfg).total[0])

    def _last_resort(self, ego, proposal, reason: str, prep: PreparedScene | None = None) -> ShieldResult:
        """Stop along the current heading from whatever state is finite; used when nothing else can run."""
        pose0 = np.asarray(getattr(ego, "pose", np.zeros(3)), float).reshape(-1)
        if pose0.shape != (3,) or not np.isfinite(pose0).all():
            pose0 = np.zeros(3)
        v0 = float(ego.speed) if np.isfinite(getattr(ego, "speed", np.nan)) else 0.0
        safe = EgoSpec(pose0, max(v0, 0.0), 0.0)
        prep = prep or PreparedScene(safe, None, None, None)
        try:
            t = np.asarray(proposal.times, float)
            times = t if not structure_violations(t, proposal.poses, self.cfg.pose_counts,
                                                  self.cfg.max_horizon) else _DEFAULT_TIMES
        except Exception:
            times = _DEFAULT_TIMES
        poses = emergency_stop(prep, times, None, self.cfg)
        m = derive_motion(prep.pose0, prep.v0, 0.0, times, poses)
        return ShieldResult(times, poses, m.speed, InterventionLevel.EMERGENCY, [], [],
                            ["emergency: comfortable stop straight ahead"],
                            f"5. Shield: emergency — {reason}; comfortable stop straight ahead.", reason)
