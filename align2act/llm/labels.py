"""Chain labels by rules over the logged expert future and the scene (DESIGN §4).

Hazards are `hazards.hazards_for` on the expert's future: the shield's footprint-to-footprint distance against
the agents' predicted boxes, the test the shield itself applies.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from ..core.polyline import polyline_arclength, project_to_polyline
from ..frames import poses_to_frame, wrap_angle
from ..scenario import Scenario
from ..scene import Scene
from ..types import EgoIndex
from .chain import NUM_POSES, POSE_DT, Chain, render
from .hazards import CRITICAL_M, HAZARD_M, hazards_for
from .prompt import Prompt, PromptConfig, build_prompt, route_context


@dataclass(frozen=True)
class LabelConfig:
    hazard_m: float = HAZARD_M
    critical_m: float = CRITICAL_M
    moving_mps: float = 0.5  # below this the ego counts as standing
    stopped_mps: float = 0.3
    start_moved_m: float = 2.0
    lane_change_m: float = 2.0  # lateral shift against the route that counts as a lane change
    # where something blocks the ego's lane (shield.blockage): the expert's largest sideways move over the
    # horizon that counts as a nudge round it, and as a pass (over the lane line with part of the car, or more)
    nudge_m: float = 0.5
    pass_m: float = 1.0
    out_m: float = 0.25  # ... reached by moving at least this much further out than it is now
    wait_mps: float = 1.5  # slowing to a crawl (or stopping) behind such a blocker is waiting for a gap
    turn_rad: float = 0.5  # heading change over 8 s that counts as a turn
    intent_mps: float = 0.8  # mean speed change over 0.5-4 s that counts as accelerating / decelerating
    at_limit_mps: float = 0.5


def chain_labels(scene: Scene, prompt: Prompt, future_poses: np.ndarray, future_speeds: np.ndarray,
                 config: LabelConfig = LabelConfig(), prompt_config: PromptConfig = PromptConfig()) -> Chain:
    """The chain for the expert future: `future_poses (16, 3)` in the ego frame, `future_speeds (16,)` m/s."""
    v0 = scene.ego.speed
    v_end = float(future_speeds[-1])
    path = np.concatenate([np.zeros((1, 2)), future_poses[:, :2]])
    moved = float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))
    dheading = float(wrap_angle(future_poses[-1, 2]))
    ctx = route_context(scene, prompt_config)
    shifts = _lateral_shifts(scene, ctx.lane_id, future_poses)
    dlat = float(shifts[-1])
    # the furthest the expert gets from the route's centreline over the horizon (a pass or nudge moves out; the
    # way back moves in, and is not one)
    route_lat = _route_offsets(scene, future_poses)
    peak = float(route_lat[1:][np.argmax(np.abs(route_lat[1:]))])
    out = abs(peak) >= config.nudge_m and abs(peak) > abs(route_lat[0]) + config.out_m

    if v0 < config.moving_mps and moved > config.start_moved_m:
        maneuver = "start"
    elif ((v0 >= config.moving_mps and v_end < config.stopped_mps)
          or (v0 < config.moving_mps and moved <= config.start_moved_m)):
        maneuver = "stop"
    elif abs(dlat) > config.lane_change_m and abs(dheading) < config.turn_rad:
        maneuver = "change_lane_left" if dlat > 0 else "change_lane_right"
    elif abs(dheading) > config.turn_rad:
        maneuver = "turn_left" if dheading > 0 else "turn_right"
    else:
        maneuver = "follow_lane"
    # round a blocker: the expert's sideways move where the lane is blocked (checked only when it could matter)
    crawls = float(np.min(future_speeds)) < config.wait_mps
    blocked = (maneuver in ("stop", "follow_lane", "change_lane_left", "change_lane_right")
               and (maneuver == "stop" or out or crawls) and lane_blocked(scene))
    if blocked and maneuver != "stop" and out:
        side = "left" if peak > 0 else "right"
        maneuver = f"pass_{side}" if abs(peak) >= config.pass_m else f"nudge_{side}"

    early = float(np.mean(future_speeds[: int(round(4.0 / POSE_DT))]))
    if maneuver == "stop":
        intent = "stop"
    elif early > v0 + config.intent_mps:
        intent = "accelerate"
    elif early < v0 - config.intent_mps:
        intent = "decelerate"
    else:
        intent = "keep"

    hazards = hazards_for(scene, prompt.agent_ids, future_poses, config.hazard_m, config.critical_m)
    limit = scene.speed_limit
    speed_state = ("above" if v0 > limit + config.at_limit_mps else
                   "at" if v0 >= limit - config.at_limit_mps else "below")
    lane = {"change_lane_left": "cross_left", "change_lane_right": "cross_right", "pass_left": "cross_left",
            "pass_right": "cross_right"}.get(maneuver, "keep")

    stops = maneuver == "stop"
    if stops and ctx.light in ("red", "yellow") and ctx.stop_line is not None and ctx.stop_line <= moved + 8.0:
        action = "stop_at_line"
    elif blocked and (stops or crawls):
        action = "wait_for_gap"  # standing behind a blocker until the way round it is clear (then round it)
    elif maneuver in ("stop", "start", "change_lane_left", "change_lane_right", "turn_left", "turn_right",
                      "pass_left", "pass_right", "nudge_left", "nudge_right"):
        action = maneuver
    elif any(h.side == "front" for h in hazards):
        action = "yield" if intent == "decelerate" else "follow"
    elif intent == "decelerate":
        action = "slow_down"
    else:
        action = "proceed"
    return Chain(maneuver, intent, hazards, ctx.light, ctx.stop_line, speed_state, lane, action)


def _lateral_shifts(scene: Scene, lane_id: int | None, poses_ego: np.ndarray) -> np.ndarray:
    """(16,) lateral move (m, left +) of the expert at each future pose against the centerline of the lane the
    ego is in now (the route centerline where the lane is unknown): a lane change shows up even when the route
    centerline itself switches lanes."""
    pts = np.vstack([scene.ego_pose[None, :2], _to_global(scene, poses_ego)])
    if lane_id is None or lane_id not in scene.map.lanes:  # as Route.project does
        line, how = scene.route.centerline[:, :2], {"ends": "clamp", "lateral": "foot"}
    else:
        line, how = scene.map.lanes[lane_id].centerline, {}
    _, lat, _ = project_to_polyline(pts, line, polyline_arclength(line), **how)
    return lat[1:] - lat[0]


def _route_offsets(scene: Scene, poses_ego: np.ndarray) -> np.ndarray:
    """(17,) offsets (m, left +) from the route centreline of the ego now and of each future pose."""
    pts = np.vstack([scene.ego_pose[None, :2], _to_global(scene, poses_ego)])
    _, lat, _ = project_to_polyline(pts, scene.route.centerline[:, :2], scene.route.arclength, ends="clamp",
                                    lateral="foot")
    return lat


def lane_blocked(scene: Scene) -> bool:
    """Whether something that will not move blocks the ego's lane and there is room to pass it, as the
    pipeline's rule proposals see it (shield.blockage with passing on)."""
    import shield

    from ..pipeline.shield_adapter import scene_to_shield  # here: the pipeline imports this module

    inp = scene_to_shield(scene)
    return shield.PreparedScene(inp.ego, inp.agents, inp.lights, inp.map).blockage(_passing_config()) is not None


@functools.cache
def _passing_config():
    """The shield's default config with passing on (built once: labels ask per frame)."""
    import dataclasses

    import shield

    base = shield.ShieldConfig()
    return dataclasses.replace(base, proposals=dataclasses.replace(base.proposals, pass_blocked=True))


def _to_global(scene: Scene, poses_ego: np.ndarray) -> np.ndarray:
    """(P, 2) global positions of poses (P, >=2) in the ego frame."""
    o = scene.ego_pose
    c, s = np.cos(o[2]), np.sin(o[2])
    p = np.asarray(poses_ego, float).reshape(-1, np.shape(poses_ego)[-1])
    return np.column_stack([o[0] + c * p[:, 0] - s * p[:, 1], o[1] + s * p[:, 0] + c * p[:, 1]])


def expert_future(scenario: Scenario, frame: int) -> tuple[np.ndarray, np.ndarray] | None:
    """The logged ego at t = 0.5 ... 8.0 s after `frame`: poses `(16, 3)` in the ego frame at `frame`,
    speeds `(16,)`; None when the log ends earlier or the expert is unknown there."""
    step = int(round(POSE_DT / scenario.dt))
    idx = frame + step * np.arange(1, NUM_POSES + 1)
    if idx[-1] >= scenario.num_frames or not scenario.ego_valid[frame] or not np.all(scenario.ego_valid[idx]):
        return None
    st = scenario.ego_states
    poses = poses_to_frame(st[idx, :3], st[frame, :3])
    speeds = np.hypot(st[idx, EgoIndex.VELOCITY_X], st[idx, EgoIndex.VELOCITY_Y])
    return poses, speeds


@dataclass
class Sample:
    """One training pair and what it came from."""

    prompt: Prompt
    output: str
    chain: Chain
    poses: np.ndarray  # (16, 3) expert future, ego frame
    scenario_token: str
    scenario_type: str
    frame: int

    def record(self) -> dict:
        return {"instruction": self.prompt.instruction, "input": self.prompt.input, "output": self.output,
                "scenario": self.scenario_token, "scenario_type": self.scenario_type, "frame": int(self.frame)}


def sample_from_scenario(scenario: Scenario, frame: int, prompt_config: PromptConfig = PromptConfig(),
                         label_config: LabelConfig = LabelConfig()) -> Sample | None:
    """The (prompt, answer) pair at one frame of a logged scenario, or None without 8 s of future."""
    fut = expert_future(scenario, frame)
    if fut is None:
        return None
    scene = scenario.scene_at(frame, max_agents=prompt_config.max_agents)
    prompt = build_prompt(scene, prompt_config)
    chain = chain_labels(scene, prompt, fut[0], fut[1], label_config, prompt_config)
    # the labels are kept either way (the evaluation scores a chain-less model's trajectory against them)
    out = render(chain if prompt_config.chain else None, fut[0], prompt_config.frame_mode, prompt.route_centerline)
    return Sample(prompt, out, chain, fut[0], scenario.token, scenario.scenario_type, frame)
