"""Check the chain's factual claims against the scene (DESIGN §5: the shield checks the reasoning too).

The facts come from the same functions that write the prompt and the training labels: `route_context` (the
light and stop line on the route, the route's maneuver) and `hazards_for` (the shield's footprint-to-footprint
distance against the agents' predicted boxes). A claim is therefore false exactly when the label the model was
trained on would have said otherwise, which makes the count comparable across models.

The hazards a trajectory meets depend on the trajectory: a model that brakes for a phantom sees no hazard on
its own path. So a claimed hazard is verified against two paths: the model's own poses and a *nominal* path
(the route centerline at the current speed, at least `nominal_min_speed`), the path the ego would drive if it
did not yield. A cautious action (stop, slow down, yield) is supported when one of its reasons holds on the
scene: a red or yellow light with its stop line ahead, a hazard on the nominal path, or a speed above the limit.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

import shield

from ..llm.chain import PASS_MANEUVERS, POSE_TIMES, Chain
from ..llm.hazards import hazards_for
from ..llm.labels import LabelConfig
from ..llm.prompt import NOMINAL_MIN_SPEED, PromptConfig, nominal_poses, route_context
from ..scene import Scene

CAUTIOUS_ACTIONS = frozenset({"stop", "stop_at_line", "slow_down", "yield", "wait_for_gap"})
# what the final action says the trajectory does; follow / yield / slow_down may rightly end moving or standing
STOPPING_ACTIONS = frozenset({"stop", "stop_at_line"})
MOVING_ACTIONS = frozenset({"proceed", "start", "change_lane_left", "change_lane_right", "turn_left", "turn_right",
                            "pass_left", "pass_right", "nudge_left", "nudge_right"})
ROUTE_MANEUVERS = frozenset({"follow_lane", "change_lane_left", "change_lane_right", "turn_left", "turn_right"})


@dataclass(frozen=True)
class VerifyConfig:
    stop_line_tolerance_m: float = 2.0  # a claimed stop line this close to the scene's counts as right
    light_relevant_m: float = 80.0  # a red/yellow light farther ahead than this is no reason to stop now
    nominal_min_speed: float = NOMINAL_MIN_SPEED  # m/s: a standing ego's nominal path still moves (what blocks it)
    stopped_speed: float = 0.5  # m/s: a trajectory slower than this over its last second ends standing
    labels: LabelConfig = LabelConfig()


@dataclass(frozen=True)
class ClaimCheck:
    """One claim of the chain against the scene. `field`: light | stop_line | hazard | speed_state | maneuver."""

    field: str
    claimed: str
    actual: str
    ok: bool


@dataclass(frozen=True)
class Verification:
    checks: tuple[ClaimCheck, ...]
    reasons: tuple[str, ...]  # verified reasons for caution: light | hazard | speed
    cautious: bool  # the chain's action (or its speed intent) holds the ego back
    route_maneuver: str
    # hazards as scene agent ids (a phantom `aK` beyond the prompt's agents as -1 - K): those the chain names,
    # and those the shield's footprint check finds on the nominal or the model's own path (precision / recall
    # of the chain's hazard step)
    hazards_claimed: tuple[int, ...] = ()
    hazards_actual: tuple[int, ...] = ()
    action: ClaimCheck | None = None  # the final action against what the model's trajectory does

    def to_dict(self) -> dict:
        """JSON-ready: every check, the action check, the hazard sets, the reasons."""
        return {"checks": [dataclasses.asdict(c) for c in self.checks],
                "action": None if self.action is None else dataclasses.asdict(self.action),
                "hazards_claimed": list(self.hazards_claimed), "hazards_actual": list(self.hazards_actual),
                "reasons": list(self.reasons), "cautious": self.cautious, "unsupported": self.unsupported,
                "route_maneuver": self.route_maneuver}

    @property
    def mismatches(self) -> tuple[ClaimCheck, ...]:
        return tuple(c for c in self.checks if not c.ok)

    @property
    def unsupported(self) -> bool:
        """A cautious action with no verified reason: not to be executed on that claim."""
        return self.cautious and not self.reasons

    def chain_line(self) -> str:
        """The mismatches as one clause for the fifth chain step ('' when every claim holds)."""
        if not self.mismatches:
            return ""
        parts = [f"{c.field} {c.claimed} (scene: {c.actual})" for c in self.mismatches]
        tail = "; caution without a verified reason" if self.unsupported else ""
        return "chain claims corrected: " + "; ".join(parts) + tail


def trajectory_motion(times: np.ndarray, poses: np.ndarray, stopped_speed: float = 0.5) -> str:
    """`stops` when the trajectory's mean speed over its last second is below `stopped_speed`, else `moves`.
    `times (T,)` s, `poses (T, 2+)` in any one frame."""
    t, xy = np.asarray(times, float), np.asarray(poses, float)[:, :2]
    if len(t) < 2 or not t[-1] > t[0]:
        raise ValueError(f"trajectory_motion: needs increasing times, got {len(t)} point(s)")
    k = max(0, int(np.searchsorted(t, t[-1] - 1.0, side="right")) - 1)
    k = min(k, len(t) - 2)
    speed = float(np.linalg.norm(xy[-1] - xy[k])) / float(t[-1] - t[k])
    return "stops" if speed < stopped_speed else "moves"


def check_action(action: str, times: np.ndarray, poses: np.ndarray, stopped_speed: float = 0.5) -> ClaimCheck | None:
    """The final action against what the trajectory does: stop / stop_at_line -> it stops; proceed, start, a
    turn or a lane change -> it moves. None for an action that allows both (follow, yield, slow_down)."""
    if action in STOPPING_ACTIONS:
        expected = "stops"
    elif action in MOVING_ACTIONS:
        expected = "moves"
    else:
        return None
    actual = trajectory_motion(times, poses, stopped_speed)
    return ClaimCheck("action", f"{action} ({expected})", actual, actual == expected)


def _fmt_line(d: float | None) -> str:
    return "none" if d is None else f"{d:.1f} m"


def verify_chain(scene: Scene, chain: Chain, agent_ids: np.ndarray, poses: np.ndarray,
                 config: VerifyConfig = VerifyConfig(), prompt_config: PromptConfig = PromptConfig(),
                 lane_changes: tuple[str, ...] = ()) -> Verification:
    """Every factual claim of `chain` against `scene`. `agent_ids`: the scene ids in prompt order (`aK` is
    `agent_ids[K]`); `poses (16, 3)`: the model's trajectory in the ego frame. `lane_changes`: the lane changes
    the scene allows beyond the route's (`change_lane_left/right` into a parallel lane that passes a blocked
    one, shield.blockage): a chain that announces one of them is right, not contradicting the route."""
    ctx = route_context(scene, prompt_config)
    checks: list[ClaimCheck] = []

    checks.append(ClaimCheck("light", chain.light, ctx.light, chain.light == ctx.light))
    if chain.light in ("red", "yellow", "green") or ctx.stop_line is not None:
        ok = (chain.stop_line is None) == (ctx.stop_line is None) and (
            ctx.stop_line is None or abs(chain.stop_line - ctx.stop_line) <= config.stop_line_tolerance_m)
        checks.append(ClaimCheck("stop_line", _fmt_line(chain.stop_line), _fmt_line(ctx.stop_line), ok))

    lc = config.labels
    v0 = scene.ego.speed
    nominal = nominal_poses(scene, max(v0, config.nominal_min_speed))
    on_nominal = hazards_for(scene, agent_ids, nominal, lc.hazard_m, lc.critical_m)
    on_own = hazards_for(scene, agent_ids, np.asarray(poses, float), lc.hazard_m, lc.critical_m)
    seen = {h.index for h in on_nominal} | {h.index for h in on_own}
    for h in chain.hazards:
        checks.append(ClaimCheck("hazard", f"a{h.index} {h.level}", "present" if h.index in seen else "absent",
                                 h.index in seen))

    limit = scene.speed_limit
    actual_speed = ("above" if v0 > limit + lc.at_limit_mps else "at" if v0 >= limit - lc.at_limit_mps else "below")
    checks.append(ClaimCheck("speed_state", chain.speed_state, actual_speed, chain.speed_state == actual_speed))

    route = _route_maneuver(scene, prompt_config)
    if chain.maneuver in ROUTE_MANEUVERS:
        allowed = route if chain.maneuver not in lane_changes else f"{route} or {chain.maneuver} (lane blocked)"
        checks.append(ClaimCheck("maneuver", chain.maneuver, allowed,
                                 chain.maneuver == route or chain.maneuver in lane_changes))
    elif chain.maneuver in PASS_MANEUVERS:  # true only where the lane is blocked and passable on that side
        allowed = " or ".join(m for m in lane_changes if m in PASS_MANEUVERS) or f"{route} (lane not blocked)"
        checks.append(ClaimCheck("maneuver", chain.maneuver, allowed, chain.maneuver in lane_changes))

    reasons = []
    if ctx.light in ("red", "yellow") and ctx.stop_line is not None and ctx.stop_line <= config.light_relevant_m:
        reasons.append("light")
    if on_nominal:
        reasons.append("hazard")
    if actual_speed == "above":
        reasons.append("speed")
    if lane_changes:  # a blocked lane: waiting for a gap to pass it is a reason to slow or stop
        reasons.append("blockage")
    cautious = (chain.action in CAUTIOUS_ACTIONS or chain.maneuver == "stop"
                or chain.speed_intent in ("decelerate", "stop"))
    ids = [int(i) for i in np.asarray(agent_ids).reshape(-1)]
    claimed = tuple(dict.fromkeys(ids[h.index] if 0 <= h.index < len(ids) else -1 - h.index for h in chain.hazards))
    actual = tuple(ids[k] for k in sorted(seen) if 0 <= k < len(ids))
    own = np.asarray(poses, float)
    action = check_action(chain.action, np.concatenate([[0.0], POSE_TIMES[:len(own)]]),
                          np.vstack([np.zeros((1, 2)), own[:, :2]]), config.stopped_speed)
    return Verification(tuple(checks), tuple(reasons), cautious, route, claimed, actual, action)


def passing_lane_changes(prep: shield.PreparedScene, rules_config: shield.ShieldConfig) -> tuple[str, ...]:
    """The chain maneuvers that pass a blocked lane at this step, when the shield's rule says the lane is
    blocked and there is room to pass: into a parallel lane (change_lane_*, pass_*), or inside the ego's lane
    (pass_*, nudge_*), on the side the rule proposals (`rules_config`) pass on; () where nothing is blocked."""
    if prep.blockage(rules_config) is None:
        return ()
    lanes = set(prep.lane_change_offsets)
    out: list[str] = []
    for o in shield.pass_offsets(prep, rules_config):
        side = "left" if o > 0 else "right"
        out += [f"change_lane_{side}", f"pass_{side}"] if float(o) in lanes else [f"pass_{side}", f"nudge_{side}"]
    return tuple(dict.fromkeys(out))


def _route_maneuver(scene: Scene, prompt_config: PromptConfig) -> str:
    """What the prompt's mission states, as a chain maneuver: a lane change, a turn within the prompt's
    lookahead, else follow_lane."""
    rm = scene.route_maneuver
    if rm.is_lane_change:
        return rm.maneuver.name.lower()
    turn = rm.next_turn
    if turn is not None and turn.distance_m <= prompt_config.turn_lookahead_m:
        return turn.maneuver.name.lower()
    return "follow_lane"
