"""The prompt: instruction context (fixed, cacheable) + planning input (this step), all in the ego frame.

Numbers are integers: positions/sizes in decimetres (0.1 m), headings in centiradians (0.01 rad), speeds in
0.1 m/s, accelerations in 0.1 m/s^2. Measured with the SmolLM2 tokenizer (one token per digit) this costs
about half the tokens of `[[x.xx, y.yy, h.hh], ...]` (see benchmarks/bench_llm.py).

The `instruction` text never changes between calls (so its KV cache is reused); the route maneuver ahead and
any user instruction open the `input` as the `Mission:` line.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shield.types import Maneuver

from ..core.config import setting, validate
from ..core.polyline import interpolate_polyline, polyline_arclength, project_to_polyline
from ..frames import points_to_frame, poses_to_frame, vectors_to_frame
from ..route_maneuver import RouteManeuver, ego_lane
from ..scene import Scene
from ..types import AgentType, EgoIndex, LightState
from ..vehicle import PACIFICA, VehicleParameters
from .chain import ACTIONS, FRAME_MODES, MANEUVERS, POSE_DT, POSE_TIMES, render_hazards
from .hazards import hazards_for

AGENT_WORDS = {AgentType.VEHICLE: "vehicle", AgentType.PEDESTRIAN: "pedestrian", AgentType.BICYCLE: "bicycle",
               AgentType.STATIC_OBJECT: "object"}
LIGHT_WORDS = {LightState.GREEN: "green", LightState.YELLOW: "yellow", LightState.RED: "red",
               LightState.UNKNOWN: "unknown"}


@dataclass(frozen=True)
class PromptConfig:
    max_agents: int = setting(32, ge=0, le=32)  # k nearest agents listed
    agent_range_m: float = setting(80.0, gt=0)  # agents farther than this are left out
    route_step_m: float = setting(10.0, gt=0)  # route centerline sampled every this many metres ahead
    route_min_ahead_m: float = setting(40.0, ge=0)
    route_max_ahead_m: float = setting(120.0, gt=0)
    history_step_s: float = setting(0.5, gt=0)
    history_s: float = setting(2.0, ge=0)
    turn_lookahead_m: float = setting(300.0, ge=0)
    # trajectory frame of the answer (stated in the instruction): the default is the one that planned best in
    # closed loop (embedded MODEL_CARD.md, "Frame choice"); "ego" is the paper's
    frame_mode: str = setting("route_delta", choices=FRAME_MODES)
    # full (pretrained instruct models) | short (~60 tokens, models trained here)
    instruction_style: str = setting("full", choices=("full", "short"))
    # the answer writes the four chain steps before the trajectory; False: the trajectory alone (the paper's
    # chain ablation: the same model and data trained without the chain)
    chain: bool = True
    # state facts derived from the scene, each by the code that also checks the chain: the ego's progress per
    # 0.5 s at its speed (`step`, route_delta's unit), the nearest agent in its path along the route (`Lead:`),
    # the agents within 3 m of the nominal drive (`Near:`, written as the Hazards step writes them). Off for
    # models trained without them: a model's prompt_config.json says which prompt it was trained on
    facts: bool = False

    def __post_init__(self) -> None:
        validate(self)


@dataclass
class Prompt:
    instruction: str  # fixed for a given config and vehicle
    input: str  # this step's mission + planning input
    agent_ids: np.ndarray  # (K,) scene agent ids in prompt order: `a{i}` is agent_ids[i]
    route_centerline: np.ndarray  # (P, 3) route centerline in the ego frame (for route-mode parsing)

    def text(self) -> str:
        return format_alpaca(self.instruction, self.input)


def format_alpaca(instruction: str, inp: str, output: str = "") -> str:
    """Alpaca layout; `prefix` (instruction part) ends with a newline so it tokenizes on its own."""
    return alpaca_prefix(instruction) + alpaca_suffix(inp) + output


def alpaca_prefix(instruction: str) -> str:
    return f"### Instruction:\n{instruction}\n"


def alpaca_suffix(inp: str) -> str:
    return f"\n### Input:\n{inp}\n\n### Response:\n"


def _i(v: float, scale: float = 10.0) -> str:
    return str(int(round(float(v) * scale)))


def instruction_text(config: PromptConfig = PromptConfig(), vehicle: VehicleParameters = PACIFICA) -> str:
    """The motion-system description (frame, units, vehicle quadrilateral) and the answer format."""
    front, rear, half_w = vehicle.front_length, -vehicle.rear_axle_to_rear_bumper, vehicle.width / 2
    quad = ", ".join(f"{_i(x)} {_i(y)}" for x, y in
                     ((front, half_w), (rear, half_w), (rear, -half_w), (front, -half_w)))
    if config.instruction_style == "short":
        # the same facts, terse: a model trained from scratch gains nothing from prose, and every prefix
        # token costs training time (the prefix is cached at inference)
        mode = {"ego": "x y heading", "route": "progress lateral",
                "route_delta": ("step lateral; step = dm progressed along the route in each 0.5 s, "
                                "lateral = dm from the route, left +")}[config.frame_mode]
        steps = "Plan, Hazards, Traffic, Action, " if config.chain else ""
        facts = ("Ego step: dm per 0.5 s at this speed. Lead: aN gap (dm, bumper to bumper) speed (along the "
                 "route), nearest in the ego's path. Near: agents within 3 m of a drive along the route at this "
                 "speed, as Hazards. " if config.facts else "")
        return (f"Ego frame: origin rear axle, x forward, y left, heading counter-clockwise. Integers: dm, "
                f"centirad, 0.1 m/s. Footprint: {quad}. Agents: aN type x y heading speed length width x1 y1. "
                f"{facts}Answer: {steps}Trajectory {config.frame_mode} ({mode}, t = 0.5..8 s).")
    if config.frame_mode == "ego":
        traj = "'Trajectory ego:' then 16 lines 'x y heading' (dm, dm, centirad) in the ego frame"
    elif config.frame_mode == "route":
        traj = ("'Trajectory route:' then 16 lines 'progress lateral' (dm) along the route centerline from "
                "the ego's projection on it, lateral positive to the left")
    else:
        traj = ("'Trajectory route_delta:' then 16 lines 'step lateral' (dm): step = the distance travelled "
                "along the route centerline during that 0.5 s step (the first from the ego's projection on it; "
                "0 or more, negative only when reversing; the same number repeated at constant speed), lateral = "
                "the offset from the centerline at the end of the step, positive to the left")
    context = (
        "You are the motion planner of an autonomous car. Frame: origin at the ego rear axle, x forward, "
        "y left, heading counter-clockwise from x, in (-pi, pi]. Units: metres, seconds, radians; every number "
        "is an integer in decimetres (0.1 m), centiradians (0.01 rad), 0.1 m/s or 0.1 m/s2. "
        f"Ego footprint corners x y: {quad}. Agents aN are listed nearest first as "
        "'aN type x y heading speed length width x1 y1' (box centre; x1 y1 = predicted centre in 1 s). "
    )
    if config.facts:
        context += (
            "The Ego line's step is the distance in dm the ego covers in 0.5 s at its current speed. 'Lead: aN "
            "gap speed' is the nearest agent in the ego's path along the route (gap bumper to bumper, speed "
            "along the route) or none. 'Near:' lists the agents whose footprint comes within 3 m of yours if you "
            "drove along the route at the current speed, written as in Hazards. "
        )
    if not config.chain:
        return context + f"Answer with {traj}, at t = 0.5 to 8.0 s every 0.5 s."
    return context + (
        "Answer with: 'Plan: maneuver speed_intent'; 'Hazards:' agents whose footprint comes within 3 m of "
        "yours (critical within 1.5 m) as 'aN side distance time level' or none; 'Traffic: light state "
        "stop_line; speed below|at|above limit; lane keep|cross_left|cross_right'; 'Action: decision'; then "
        f"{traj}, at t = 0.5 to 8.0 s every 0.5 s. Maneuvers: {' '.join(MANEUVERS)}. "
        f"Actions: {' '.join(ACTIONS)}."
    )


# ------------------------------------------------------------------------------------- route context


@dataclass
class RouteContext:
    """Where the ego is on its route and what lies ahead (shared by prompt and labels)."""

    s_ego: float  # arc length of the ego's projection on the route centerline (m)
    lateral: float  # ego's offset from the route centerline (m, left +)
    mission: str  # e.g. "turn left at the intersection in 24 m"
    light: str  # none | green | yellow | red | unknown (of the next stop line on the route)
    stop_line: float | None  # m from the rear axle along the route to that stop line
    lane_id: int | None  # the lane the ego is in (route lane preferred)


_LANE_CHANGE_WORDS = {Maneuver.CHANGE_LANE_LEFT: "change to the left lane",
                      Maneuver.CHANGE_LANE_RIGHT: "change to the right lane"}


def mission_text(maneuver: RouteManeuver, turn_lookahead_m: float) -> str:
    """The route's maneuver in the prompt's words; a turn is named once it lies within the lookahead."""
    if maneuver.is_lane_change:
        return _LANE_CHANGE_WORDS[maneuver.maneuver]
    turn = maneuver.next_turn
    if turn is None or turn.distance_m > turn_lookahead_m:
        return "keep lane"
    words = "make a u-turn" if turn.u_turn else ("turn left" if turn.maneuver is Maneuver.TURN_LEFT else "turn right")
    ahead = int(round(turn.distance_m))
    return f"{words} at the intersection in {ahead} m" if turn.distance_m > 1 else f"{words} now"


def route_context(scene: Scene, config: PromptConfig = PromptConfig()) -> RouteContext:
    route, mp = scene.route, scene.map
    pose = scene.ego_pose
    s_ego, lateral = route.project(pose[:2])
    lane_id = ego_lane(route, mp, pose)
    mission = mission_text(scene.route_maneuver, config.turn_lookahead_m)
    light, stop = "none", None
    best = np.inf
    for sl in mp.stop_lines:
        lanes = [i for i in sl.lane_ids if i in route.lane_ids]
        if not lanes:
            continue
        s_line, _ = route.project(sl.line.mean(axis=0))
        ahead = s_line - s_ego
        if -1.0 < ahead < best:
            best = ahead
            state = None
            for lid in lanes:
                state = scene.traffic_lights.state_of(lid)
                if state is not None:
                    break
            light = LIGHT_WORDS[state] if state is not None else "none"
            stop = max(0.0, ahead)
    if light == "none":
        # a light on the ego's route lane without a mapped stop line still counts
        for lid in route.lane_ids:
            state = scene.traffic_lights.state_of(lid)
            if state is not None:
                light = LIGHT_WORDS[state]
                break
    return RouteContext(s_ego, lateral, mission, light, stop if light != "none" else None, lane_id)


def route_centerline_ego(scene: Scene, behind_m: float = 20.0, ahead_m: float = 200.0) -> np.ndarray:
    """The route centerline `(P, 3)` in the ego frame, cropped to [-behind_m, ahead_m] around the ego."""
    c = scene.route.centerline
    cum = polyline_arclength(c)
    s_ego, _ = scene.route.project(scene.ego_pose[:2])
    keep = (cum >= s_ego - behind_m) & (cum <= s_ego + ahead_m)
    idx = np.nonzero(keep)[0]
    lo = max(0, (idx[0] if len(idx) else 0) - 1)
    hi = min(len(c), (idx[-1] if len(idx) else len(c) - 1) + 2)
    part = c[lo:hi] if hi - lo >= 2 else c
    return poses_to_frame(part, scene.ego_pose)


NOMINAL_MIN_SPEED = 3.0  # m/s: the nominal drive of a standing ego still moves, to find what stands in its way


def nominal_poses(scene: Scene, speed: float) -> np.ndarray:
    """`(16, 3)` ego-frame poses along the route centerline at constant `speed` from the ego's projection: the
    drive the ego would make if it neither yielded nor changed speed (the chain's verification checks claimed
    hazards on it; the prompt's stated facts name the agents near it)."""
    line = route_centerline_ego(scene)
    cum = polyline_arclength(line[:, :2])
    s0 = project_to_polyline(np.zeros((1, 2)), line[:, :2], cum)[0]
    xy, heading = interpolate_polyline(line[:, :2], cum, np.clip(s0[0] + speed * POSE_TIMES, 0.0, cum[-1]))
    return np.column_stack([xy, heading])


# ---------------------------------------------------------------------------------------- the prompt


def build_prompt(scene: Scene, config: PromptConfig = PromptConfig(), user_instruction: str | None = None) -> Prompt:
    """Scene -> Prompt (instruction + input), everything in the ego frame."""
    origin = scene.ego_pose
    ctx = route_context(scene, config)
    lines = []
    mission = ctx.mission
    if scene.route.instruction and scene.route.instruction != "follow the route":
        mission += f"; {scene.route.instruction}"
    if user_instruction:
        mission += f"; {user_instruction.strip()}"
    lines.append(f"Mission: {mission}")
    st = scene.ego.state
    lines.append(f"Ego: speed {_i(scene.ego.speed)} accel {_i(st[EgoIndex.ACCELERATION_X])} "
                 f"yaw_rate {_i(st[EgoIndex.ANGULAR_VELOCITY], 100)} steer {_i(st[EgoIndex.STEERING_ANGLE], 100)}"
                 + (f" step {_i(POSE_DT * scene.ego.speed)}" if config.facts else ""))
    # history at 0.5 s steps, oldest first, excluding now (which is the origin)
    hist = []
    times = scene.history_times
    for t in np.arange(-config.history_s, 0.0, config.history_step_s):
        j = int(np.argmin(np.abs(times - t)))
        if abs(times[j] - t) < 0.051:
            p = poses_to_frame(scene.ego_history[j, :3], origin)
            hist.append(f"{_i(p[0])} {_i(p[1])} {_i(p[2], 100)}")
    lines.append("History: " + (", ".join(hist) if hist else "none"))
    # agents, nearest first (Scene already sorts them), within range
    ag = scene.agents
    ids = np.zeros(0, np.int64)
    if len(ag):
        d = np.linalg.norm(ag.states[:, :2] - origin[:2], axis=1)
        order = np.argsort(d, kind="stable")
        order = order[d[order] <= config.agent_range_m][: config.max_agents]
        ids = ag.ids[order]
        centres = poses_to_frame(ag.states[order, :3], origin)
        vel = vectors_to_frame(ag.states[order, 3:5], origin)
        speed = np.hypot(vel[:, 0], vel[:, 1])
        pred1 = _predicted_at(ag, order, 1.0)
        pred1 = points_to_frame(pred1, origin) if pred1 is not None else centres[:, :2] + vel
        rows = []
        for k, j in enumerate(order):
            c = centres[k]
            rows.append(f"a{k} {AGENT_WORDS[AgentType(int(ag.types[j]))]} {_i(c[0])} {_i(c[1])} {_i(c[2], 100)} "
                        f"{_i(speed[k])} {_i(ag.sizes[j, 0])} {_i(ag.sizes[j, 1])} "
                        f"{_i(pred1[k, 0])} {_i(pred1[k, 1])}")
        lines.append("Agents:" + ("\n" + "\n".join(rows) if rows else " none"))
    else:
        lines.append("Agents: none")
    centre = route_centerline_ego(scene)  # (P, 3) ego frame: the Prompt's, and the lead's reference
    if config.facts:
        lead = _lead_text(scene, centre[:, :2], ag.sizes[order], centres, vel) if len(ids) else "none"
        lines.append(f"Lead: {lead}")
        nominal = nominal_poses(scene, max(scene.ego.speed, NOMINAL_MIN_SPEED))
        lines.append("Near: " + render_hazards(hazards_for(scene, ids, nominal)))
    # route centerline ahead, sparse
    rc = route_centerline_ego(scene, behind_m=0.0, ahead_m=config.route_max_ahead_m + config.route_step_m)
    ahead = float(np.clip(8.0 * scene.ego.speed + 20.0, config.route_min_ahead_m, config.route_max_ahead_m))
    cum = polyline_arclength(rc)
    s0 = float(project_to_polyline(np.zeros((1, 2)), rc[:, :2], cum)[0][0])
    stations = np.arange(config.route_step_m, ahead + 1e-6, config.route_step_m) + s0
    stations = stations[stations <= cum[-1]]
    pts = np.column_stack([np.interp(stations, cum, rc[:, 0]), np.interp(stations, cum, rc[:, 1])])
    lines.append("Route: " + (", ".join(f"{_i(x)} {_i(y)}" for x, y in pts) if len(pts) else "ends"))
    lines.append("Lane: " + _lane_text(scene, ctx.lane_id))
    if ctx.light == "none":
        lines.append("Light: none")
    else:
        lines.append(f"Light: {ctx.light}" + (f" stop_line {_i(ctx.stop_line)}" if ctx.stop_line is not None else ""))
    lines.append(f"Speed limit: {_i(scene.speed_limit)}")
    return Prompt(instruction_text(config, scene.vehicle), "\n".join(lines), ids, centre)


def _lead_text(scene: Scene, line: np.ndarray, sizes: np.ndarray, centres: np.ndarray, vel: np.ndarray) -> str:
    """`aK gap G speed V` for the nearest listed agent ahead whose box overlaps the ego's sideways if the ego
    kept its offset from the route centreline (the route's arc length and offset of box centres `(K, 2+)`, ego
    frame): G bumper to bumper along the route (dm, 0 when they overlap), V its velocity along the route there
    (0.1 m/s; negative: coming towards the ego). `line (P, 2)`: the route centreline in the ego frame. `none`
    when nothing is in that path."""
    cum = polyline_arclength(line)
    pts = np.vstack([np.zeros((1, 2)), centres[:, :2]])
    s, lat, seg = project_to_polyline(pts, line, cum, ends="clamp", lateral="foot")
    ahead = s[1:] - s[0]
    in_path = (ahead > 0.0) & (np.abs(lat[1:] - lat[0]) < 0.5 * (scene.vehicle.width + sizes[:, 1]))
    if not in_path.any():
        return "none"
    gap = ahead - scene.vehicle.front_length - 0.5 * sizes[:, 0]
    k = int(np.flatnonzero(in_path)[np.argmin(gap[in_path])])
    d = line[seg[k + 1] + 1] - line[seg[k + 1]]
    along = float(vel[k] @ d) / max(float(np.hypot(d[0], d[1])), 1e-9)
    return f"a{k} gap {_i(max(float(gap[k]), 0.0))} speed {_i(along)}"


def _predicted_at(agents, order: np.ndarray, t: float) -> np.ndarray | None:
    if agents.predictions is None or agents.prediction_times is None or len(agents.prediction_times) == 0:
        return None
    j = int(np.argmin(np.abs(agents.prediction_times - t)))
    if abs(agents.prediction_times[j] - t) > 0.051:
        return None
    return agents.predictions[order, j, :2]


def _lane_text(scene: Scene, lane_id: int | None) -> str:
    """Lateral offsets (dm) of the ego lane's left and right boundaries at the ego, their types, neighbours."""
    if lane_id is None or lane_id not in scene.map.lanes:
        return "unknown"
    lane = scene.map.lanes[lane_id]
    origin = scene.ego_pose

    def offset(boundary: np.ndarray) -> int:
        local = points_to_frame(boundary, origin)
        j = int(np.argmin(np.abs(local[:, 0]) + 0.0 * local[:, 1]))
        return int(round(local[j, 1] * 10))

    lt, rt = lane.left_boundary_type.name.lower(), lane.right_boundary_type.name.lower()
    nb = []
    if lane.left_neighbor is not None:
        nb.append("left")
    if lane.right_neighbor is not None:
        nb.append("right")
    return (f"left {offset(lane.left_boundary)} {lt}, right {offset(lane.right_boundary)} {rt}; "
            f"neighbours {' '.join(nb) if nb else 'none'}")
