"""THE output grammar of the Align2ActChain, in one place: render labels + trajectory to text, parse text back.

The answer the model writes (every number an integer; units stated in the instruction context):

    Plan: turn_left decelerate
    Hazards: a3 front 24 15 hazard; a7 left 12 30 critical      (or `Hazards: none`; at most 4, nearest first)
    Traffic: light red 234; speed below; lane keep              (`light none` when no light; stop line in dm)
    Action: stop_at_line
    Trajectory ego:                                             (or `Trajectory route:`, `Trajectory route_delta:`)
    85 0 0                                                      16 lines, t = 0.5 ... 8.0 s
    ...

Hazard fields: prompt index of the agent (`a3` = the 4th agent listed in the prompt), side of the ego it is
on, footprint-to-footprint distance (dm) and time (0.1 s) of closest approach, level. Trajectory lines:
`ego` mode `x y heading` (dm, dm, 0.01 rad) in the ego frame; `route` mode `progress lateral` (dm, dm) along
the route centerline from the ego's projection on it, lateral positive to the left; `route_delta` mode
`step lateral` (dm, dm): the progress made along the centerline during that 0.5 s step (the first from the
ego's projection; >= 0 unless reversing) and the lateral offset as in route mode, so constant speed is one
number repeated. The parser sums the steps into progress and converts route poses to ego-frame poses given
the route centerline in the ego frame.

Without the chain (`PromptConfig.chain` False, the paper's ablation: the same model trained to write the
trajectory only) the answer is the `Trajectory` section alone, and a parsed `Proposal.chain` is None.

`parse` is total: it never raises; it returns a `Proposal` or a `ParseFailure(reason)`.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from ..core.polyline import interpolate_polyline, polyline_arclength, project_to_polyline

NUM_POSES = 16
POSE_DT = 0.5
POSE_TIMES = POSE_DT * np.arange(1, NUM_POSES + 1)  # (16,) s
MAX_HAZARDS = 4

# pass_*: round a blocker in the ego's lane (into the next lane, or over the centre line with part of the car);
# nudge_*: sideways within the lane round a blocker (cones); both only where something blocks the lane
MANEUVERS = ("follow_lane", "change_lane_left", "change_lane_right", "turn_left", "turn_right", "stop", "start",
             "pass_left", "pass_right", "nudge_left", "nudge_right")
PASS_MANEUVERS = ("pass_left", "pass_right", "nudge_left", "nudge_right")
SPEED_INTENTS = ("accelerate", "keep", "decelerate", "stop")
SIDES = ("front", "rear", "left", "right")
LEVELS = ("hazard", "critical", "collision")
LIGHTS = ("none", "green", "yellow", "red", "unknown")
SPEED_STATES = ("below", "at", "above")
LANE_STATES = ("keep", "cross_left", "cross_right")
ACTIONS = ("proceed", "follow", "yield", "slow_down", "stop", "stop_at_line", "start",
           "change_lane_left", "change_lane_right", "turn_left", "turn_right",
           "pass_left", "pass_right", "nudge_left", "nudge_right", "wait_for_gap")
# what the shield is told of a chain maneuver (it knows lane changes and turns): a pass may cross the lane line
SHIELD_MANEUVER = {"pass_left": "change_lane_left", "pass_right": "change_lane_right",
                   "nudge_left": "follow_lane", "nudge_right": "follow_lane"}
FRAME_MODES = ("ego", "route", "route_delta")
FrameMode = Literal["ego", "route", "route_delta"]

# Bounds on the integers of a pose line (beyond them the line is rejected as implausible).
MAX_XY_DM = 9999  # 1 km
MAX_HEADING_CRAD = 315  # pi = 314.16 crad
MAX_LATERAL_DM = 999
MAX_STEP_DM = 999  # route_delta: |progress per 0.5 s| <= 99.9 m (200 m/s)


@dataclass(frozen=True)
class Hazard:
    """One agent the ego's footprint comes near: prompt index, side, distance (m), time (s), level."""

    index: int
    side: str
    distance: float
    time: float
    level: str


@dataclass(frozen=True)
class Chain:
    """The four chain steps (labels for training, or what the model said)."""

    maneuver: str = "follow_lane"
    speed_intent: str = "keep"
    hazards: tuple[Hazard, ...] = ()
    light: str = "none"
    stop_line: float | None = None  # m ahead of the rear axle along the route; None = no stop line
    speed_state: str = "below"
    lane: str = "keep"
    action: str = "proceed"

    def __post_init__(self) -> None:
        for name, allowed in (("maneuver", MANEUVERS), ("speed_intent", SPEED_INTENTS), ("light", LIGHTS),
                              ("speed_state", SPEED_STATES), ("lane", LANE_STATES), ("action", ACTIONS)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"chain.{name}: {getattr(self, name)!r} is not one of {allowed}")
        object.__setattr__(self, "hazards", tuple(self.hazards))


@dataclass
class Proposal:
    """A parsed answer: the chain and `poses (16, 3)` [x, y, heading] in the ego frame (rear axle at t = 0),
    at `times (16,)` = 0.5 ... 8.0 s. `route_poses (16, 2)` [progress, lateral] (m, cumulative progress) when
    written in route or route_delta mode."""

    chain: Chain | None  # None: an answer without the chain (the chain ablation, PromptConfig.chain False)
    poses: np.ndarray
    frame_mode: str = "ego"
    route_poses: np.ndarray | None = None
    times: np.ndarray = field(default_factory=lambda: POSE_TIMES.copy())

    @property
    def maneuver(self) -> str | None:
        return None if self.chain is None else self.chain.maneuver

    @property
    def hazards(self) -> tuple[Hazard, ...]:
        return () if self.chain is None else self.chain.hazards

    @property
    def action(self) -> str | None:
        return None if self.chain is None else self.chain.action


@dataclass(frozen=True)
class ParseFailure:
    """Why a text is not a valid answer (for counting and for the fallback's report)."""

    reason: str

    def __bool__(self) -> bool:  # `if result:` reads as "parsed"
        return False


# ------------------------------------------------------------------------------------------ helpers


def _alt(options: tuple[str, ...]) -> str:
    # longest first so that e.g. `stop_at_line` is tried before `stop`
    return "(" + "|".join(sorted(options, key=len, reverse=True)) + ")"


# `[0-9]`, never `\d`: `\d` matches every Unicode digit (`a٣` would be agent 3); the grammar is ASCII.
_INT = r"-?(?:0|[1-9][0-9]{0,3})"
_UINT = r"(?:0|[1-9][0-9]{0,3})"
_HEAD = r"-?(?:0|[1-9][0-9]?|[12][0-9][0-9]|30[0-9]|31[0-5])"  # |heading| <= 315 centirad
_LAT = r"-?(?:0|[1-9][0-9]{0,2})"  # |lateral| <= 999 dm
HAZARD_RE = rf"a([0-9]{{1,2}}) {_alt(SIDES)} ({_UINT}) ({_UINT}) {_alt(LEVELS)}"
PLAN_RE = rf"Plan: {_alt(MANEUVERS)} {_alt(SPEED_INTENTS)}"
HAZARDS_RE = rf"Hazards: (none|{HAZARD_RE}(?:; {HAZARD_RE}){{0,{MAX_HAZARDS - 1}}})"
TRAFFIC_RE = (rf"Traffic: light {_alt(LIGHTS)}(?: ({_UINT}))?; speed {_alt(SPEED_STATES)}; "
              rf"lane {_alt(LANE_STATES)}")
ACTION_RE = rf"Action: {_alt(ACTIONS)}"
HEADER_RE = rf"Trajectory {_alt(FRAME_MODES)}:"
EGO_POSE_RE = rf"({_INT}) ({_INT}) ({_HEAD})"
ROUTE_POSE_RE = rf"({_INT}) ({_LAT})"
ROUTE_DELTA_POSE_RE = rf"({_LAT}) ({_LAT})"  # |step| <= MAX_STEP_DM = 999, |lateral| <= 999
POSE_RES = {"ego": EGO_POSE_RE, "route": ROUTE_POSE_RE, "route_delta": ROUTE_DELTA_POSE_RE}

_LINE_BREAK = re.compile(r"\r\n|\n|\r")
_BLANKS = " \t"

_SECTIONS = ("Plan", "Hazards", "Traffic", "Action", "Trajectory")


@dataclass(frozen=True)
class StatedFacts:
    """What the prompt states and the chain's Traffic step repeats: the light of the next stop line on the
    route and that line's distance in dm (None: no light, or no line)."""

    light: str
    stop_line_dm: int | None = None

    def traffic_re(self) -> str:
        """TRAFFIC_RE with the light and the stop line fixed to these (speed and lane still free)."""
        stop = f" {self.stop_line_dm}" if self.stop_line_dm is not None else ""
        return (rf"Traffic: light {self.light}{stop}; speed {_alt(SPEED_STATES)}; "
                rf"lane {_alt(LANE_STATES)}")


_LIGHT_LINE = re.compile(rf"^Light: {_alt(LIGHTS)}(?: stop_line ({_UINT}))?$", re.MULTILINE)


def stated_facts(prompt_input: str) -> StatedFacts | None:
    """The facts a prompt's input text states (its `Light:` line), or None when it has no such line."""
    m = _LIGHT_LINE.search(prompt_input)
    if m is None:
        return None
    return StatedFacts(m.group(1), int(m.group(2)) if m.group(2) is not None else None)


def grammar_regex(frame_mode: str = "ego", num_poses: int = NUM_POSES, facts: StatedFacts | None = None,
                  chain: bool = True) -> str:
    """The whole answer as one regular expression (used by constrained decoding). With `facts`, the Traffic
    step must repeat the light and stop line the prompt states: the model still decides the maneuver, the
    hazards, the action and the trajectory. `chain` False: the trajectory alone (the chain ablation)."""
    if frame_mode not in POSE_RES:
        raise ValueError(f"frame_mode: {frame_mode!r} is not one of {FRAME_MODES}")
    pose = POSE_RES[frame_mode]
    # strip capture groups: the decoder only needs acceptance
    plain = lambda r: r.replace("(?:", "\x00").replace("(", "(?:").replace("\x00", "(?:")  # noqa: E731
    traffic = TRAFFIC_RE if facts is None else facts.traffic_re()
    lines = ([PLAN_RE, HAZARDS_RE, traffic, ACTION_RE] if chain else []) + [f"Trajectory {frame_mode}:"]
    return "\n".join(plain(x) for x in lines) + "\n" + f"(?:{plain(pose)}\n){{{num_poses - 1}}}{plain(pose)}\n?"


def _dm(value: float) -> int:
    return int(round(float(value) * 10.0))


def ego_to_route(poses: np.ndarray, centerline: np.ndarray) -> np.ndarray:
    """Ego-frame poses (T, 3) -> (T, 2) [progress from the ego's own projection, lateral] along the route
    centerline given in the ego frame (P, 2|3)."""
    line = _dedupe(np.asarray(centerline, float)[:, :2])
    cum = polyline_arclength(line)
    s0, _, _ = project_to_polyline(np.zeros((1, 2)), line, cum)
    s, lat, _ = project_to_polyline(np.asarray(poses, float)[:, :2], line, cum)
    return np.column_stack([s - s0[0], lat])


def route_to_ego(route_poses: np.ndarray, centerline: np.ndarray) -> np.ndarray:
    """(T, 2) [progress, lateral] -> ego-frame poses (T, 3); heading from the direction of travel
    (the previous heading where the ego barely moves, 0 = the current heading at the start)."""
    line = _dedupe(np.asarray(centerline, float)[:, :2])
    cum = polyline_arclength(line)
    s0, _, _ = project_to_polyline(np.zeros((1, 2)), line, cum)
    rp = np.asarray(route_poses, float)
    pts, head = interpolate_polyline(line, cum, s0[0] + rp[:, 0])
    normal = np.column_stack([-np.sin(head), np.cos(head)])
    xy = pts + rp[:, 1:2] * normal
    prev, h_prev = np.zeros(2), 0.0
    headings = np.empty(len(xy))
    for i, p in enumerate(xy):
        step = p - prev
        if np.hypot(*step) > 0.2:
            h_prev = math.atan2(step[1], step[0])
            prev = p
        headings[i] = h_prev
    return np.column_stack([xy, headings])


def _dedupe(line: np.ndarray) -> np.ndarray:
    keep = np.concatenate([[True], np.linalg.norm(np.diff(line, axis=0), axis=1) > 1e-6])
    line = line[keep]
    if len(line) < 2:
        raise ValueError(f"route centerline: needs 2 distinct points, got {len(line)}")
    return line


# ------------------------------------------------------------------------------------------- render


def render_hazards(hazards: tuple[Hazard, ...]) -> str:
    """`aN side distance time level; ...` (nearest first, at most MAX_HAZARDS) or `none`: the Hazards step's
    text, and the prompt's Near line (the same facts on the nominal drive)."""
    if not hazards:
        return "none"
    return "; ".join(f"a{h.index} {h.side} {max(0, _dm(h.distance))} {max(0, _dm(h.time))} {h.level}"
                     for h in hazards[:MAX_HAZARDS])


def render_chain(chain: Chain) -> str:
    """The four chain lines (no trailing newline)."""
    hz = render_hazards(chain.hazards)
    stop = ("" if chain.stop_line is None or chain.light == "none"
            else f" {min(MAX_XY_DM, max(0, _dm(chain.stop_line)))}")
    return "\n".join([
        f"Plan: {chain.maneuver} {chain.speed_intent}",
        f"Hazards: {hz}",
        f"Traffic: light {chain.light}{stop}; speed {chain.speed_state}; lane {chain.lane}",
        f"Action: {chain.action}",
    ])


def render_trajectory(poses: np.ndarray, frame_mode: str = "ego", route_centerline: np.ndarray | None = None) -> str:
    """`Trajectory <mode>:` and 16 integer lines from ego-frame poses (16, 3)."""
    poses = np.asarray(poses, dtype=np.float64)
    if poses.shape != (NUM_POSES, 3):
        raise ValueError(f"poses: expected shape ({NUM_POSES}, 3), got {poses.shape}")
    if frame_mode == "ego":
        h = np.arctan2(np.sin(poses[:, 2]), np.cos(poses[:, 2]))
        rows = [(_clip(_dm(x), MAX_XY_DM), _clip(_dm(y), MAX_XY_DM), _clip(int(round(a * 100)), MAX_HEADING_CRAD))
                for x, y, a in zip(poses[:, 0], poses[:, 1], h)]
    elif frame_mode == "route":
        if route_centerline is None:
            raise ValueError("route_centerline: needed to render a trajectory in route mode")
        rp = ego_to_route(poses, route_centerline)
        rows = [(_clip(_dm(s), MAX_XY_DM), _clip(_dm(lat), MAX_LATERAL_DM)) for s, lat in rp]
    elif frame_mode == "route_delta":
        if route_centerline is None:
            raise ValueError("route_centerline: needed to render a trajectory in route_delta mode")
        rp = ego_to_route(poses, route_centerline)
        # steps of the rounded cumulative progress, so the parser's sum reproduces route mode's numbers
        # exactly (no rounding error accumulates over the 16 steps)
        cum = np.array([_dm(s) for s in rp[:, 0]], dtype=np.int64)
        steps = np.diff(np.concatenate([[0], cum])).tolist()
        rows = [(_clip(d, MAX_STEP_DM), _clip(_dm(lat), MAX_LATERAL_DM)) for d, lat in zip(steps, rp[:, 1])]
    else:
        raise ValueError(f"frame_mode: {frame_mode!r} is not one of {FRAME_MODES}")
    return f"Trajectory {frame_mode}:\n" + "\n".join(" ".join(str(v) for v in r) for r in rows)


def _clip(v: int, bound: int) -> int:
    return max(-bound, min(bound, v))


def render(chain: Chain | None, poses: np.ndarray, frame_mode: str = "ego",
           route_centerline: np.ndarray | None = None) -> str:
    """The whole answer text; `chain` None: the trajectory alone (the chain ablation)."""
    traj = render_trajectory(poses, frame_mode, route_centerline)
    return traj if chain is None else render_chain(chain) + "\n" + traj


# -------------------------------------------------------------------------------------------- parse


def parse(text: object, frame_mode: str | None = None, route_centerline: np.ndarray | None = None,
          num_poses: int = NUM_POSES, chain: bool = True) -> Proposal | ParseFailure:
    """Text -> Proposal, or ParseFailure(reason). Never raises.

    frame_mode: the mode the caller expects (None = accept the one the header names);
    route_centerline: (P, 2|3) the route centerline in the ego frame, needed for route mode;
    chain: the answer has the four chain steps (False: the trajectory alone, and Proposal.chain is None)."""
    try:
        return _parse(text, frame_mode, route_centerline, num_poses, chain)
    except Exception as exc:  # noqa: BLE001 - totality is the contract; a bug here must not crash planning
        return ParseFailure(f"internal parser error: {type(exc).__name__}: {exc}")


def _parse(text, frame_mode, route_centerline, num_poses, with_chain=True) -> Proposal | ParseFailure:
    if not isinstance(text, str):
        return ParseFailure(f"not text: {type(text).__name__}")
    # ASCII line breaks and blanks only: str.splitlines/strip also split on U+2028, U+0085, ... and
    # strip U+00A0, which the grammar (and the constrained decoder) never produce.
    lines = [ln.strip(_BLANKS) for ln in _LINE_BREAK.split(text) if ln.strip(_BLANKS)]
    if not lines:
        return ParseFailure("empty answer")
    seen: list[str] = []
    for ln in lines:
        head = ln.split(":", 1)[0].split(" ", 1)[0]
        if head in _SECTIONS and ":" in ln:
            if head in seen:
                return ParseFailure(f"repeated section {head!r}")
            seen.append(head)
    if not with_chain:
        if seen != ["Trajectory"]:
            return ParseFailure("an answer without the chain has the trajectory only" if "Trajectory" in seen
                                else "missing section 'Trajectory'")
        return _parse_trajectory(lines, frame_mode, route_centerline, num_poses, None)
    if seen[:5] != list(_SECTIONS):
        missing = [s for s in _SECTIONS if s not in seen]
        return ParseFailure(f"missing section {missing[0]!r}" if missing else f"sections out of order: {seen}")
    if len(lines) < 5:
        return ParseFailure("truncated before the trajectory")
    m = re.fullmatch(PLAN_RE, lines[0])
    if not m:
        return ParseFailure(f"bad Plan line: {lines[0][:80]!r}")
    maneuver, intent = m.group(1), m.group(2)
    hz_line = re.fullmatch(HAZARDS_RE, lines[1])
    if not hz_line:
        return ParseFailure(f"bad Hazards line: {lines[1][:80]!r}")
    hazards = []
    if hz_line.group(1) != "none":
        for hm in re.finditer(HAZARD_RE, lines[1]):
            hazards.append(Hazard(int(hm.group(1)), hm.group(2), int(hm.group(3)) / 10.0, int(hm.group(4)) / 10.0,
                                  hm.group(5)))
    m = re.fullmatch(TRAFFIC_RE, lines[2])
    if not m:
        return ParseFailure(f"bad Traffic line: {lines[2][:80]!r}")
    light, stop, speed_state, lane = m.group(1), m.group(2), m.group(3), m.group(4)
    m = re.fullmatch(ACTION_RE, lines[3])
    if not m:
        return ParseFailure(f"bad Action line: {lines[3][:80]!r}")
    action = m.group(1)
    chain = Chain(maneuver, intent, tuple(hazards), light, None if stop is None else int(stop) / 10.0,
                  speed_state, lane, action)
    return _parse_trajectory(lines[4:], frame_mode, route_centerline, num_poses, chain)


def _parse_trajectory(lines, frame_mode, route_centerline, num_poses, chain) -> Proposal | ParseFailure:
    """The trajectory section (`Trajectory <mode>:` and its pose lines) -> Proposal with `chain`."""
    m = re.fullmatch(HEADER_RE, lines[0])
    if not m:
        return ParseFailure(f"bad Trajectory header: {lines[0][:80]!r}")
    mode = m.group(1)
    if frame_mode is not None and mode != frame_mode:
        return ParseFailure(f"trajectory in {mode!r} mode, expected {frame_mode!r}")
    pose_lines = lines[1:]
    if len(pose_lines) != num_poses:
        return ParseFailure(f"expected {num_poses} poses, got {len(pose_lines)}")
    pose_re = POSE_RES[mode]
    values = []
    for i, ln in enumerate(pose_lines):
        pm = re.fullmatch(pose_re, ln)
        if not pm:
            return ParseFailure(f"bad pose line {i + 1}: {ln[:40]!r}")
        values.append([int(g) for g in pm.groups()])
    arr = np.asarray(values, dtype=np.float64)
    if mode == "ego":
        if np.any(np.abs(arr[:, 2]) > MAX_HEADING_CRAD):
            return ParseFailure("heading outside (-pi, pi]")
        poses = np.column_stack([arr[:, :2] / 10.0, arr[:, 2] / 100.0])
        return Proposal(chain, poses, "ego")
    if route_centerline is None:
        return ParseFailure(f"{mode} mode needs the route centerline")
    if np.any(np.abs(arr[:, 1]) > MAX_LATERAL_DM):
        return ParseFailure("lateral offset beyond 100 m")
    if mode == "route_delta":
        if np.any(np.abs(arr[:, 0]) > MAX_STEP_DM):
            return ParseFailure("progress step beyond 99.9 m per 0.5 s")
        arr = np.column_stack([np.cumsum(arr[:, 0]), arr[:, 1]])  # steps -> progress from the ego
    rp = arr / 10.0
    try:
        poses = route_to_ego(rp, route_centerline)
    except ValueError as exc:
        return ParseFailure(f"route centerline unusable: {exc}")
    if not np.all(np.isfinite(poses)):
        return ParseFailure("non-finite pose after route conversion")
    return Proposal(chain, poses, mode, route_poses=rp)
