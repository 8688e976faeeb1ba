"""CommonRoad traffic lights -> per-lane light timelines and stop lines.

CommonRoad puts a light at the end of the incoming lanelets that reference it (`trafficLightRef`), with
a cycle of (colour, duration in time steps) elements repeating from `timeOffset`, and optionally a
`stopLine` on the lanelet. Imported as:
- the lanes a light controls: the lanelets that reference it when its direction is `all`; for a
  turn-specific light (left, straight, right and their pairs), those lanelets' successors whose turn
  matches (a lane carries one light state, so two lights on one lanelet are told apart by where they lead);
- its stop line: the referencing lanelet's `stopLine` where given, else the lanelet's end (left to right);
- its state per 0.1 s frame: the cycle at the source time step of that frame (the cycle repeats, so the
  padded history before the recording has states too); red and red-yellow -> RED, yellow -> YELLOW,
  green -> GREEN, inactive -> UNKNOWN.
Not imported, and listed with the reason in `metadata['traffic_lights']['not_imported']` (and warned
about): inactive lights, lights without a valid cycle, lights no lanelet references, turn-specific
lights that match no successor, and a second light on a lane that already has one.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..map import MapData, StopLine
from ..scenario import DT, LightTimeline
from ..types import LightState
from .common import turn_of

STATES = {"red": LightState.RED, "redYellow": LightState.RED, "yellow": LightState.YELLOW,
          "green": LightState.GREEN, "inactive": LightState.UNKNOWN}
DIRECTION_TURNS = {"all": None, "left": {"left"}, "right": {"right"}, "straight": {"straight"},
                   "leftStraight": {"left", "straight"}, "straightRight": {"straight", "right"},
                   "leftRight": {"left", "right"}}


@dataclass
class ControlledLane:
    """One lane under one light: its stop line and the light's cycle (durations in source time steps)."""

    light_id: int
    lane_id: int
    stop_line: StopLine
    durations: np.ndarray  # (K,) int > 0
    states: np.ndarray  # (K,) LightState
    time_offset: int


def cycle_states(durations: np.ndarray, states: np.ndarray, time_offset: int, steps: np.ndarray) -> np.ndarray:
    """The state `(S,)` at each source time step `steps (S,)` of a cycle repeating from `time_offset`."""
    ends = np.cumsum(durations)
    phase = np.mod(np.asarray(steps, dtype=np.int64) - int(time_offset), int(ends[-1]))
    return np.asarray(states)[np.searchsorted(ends, phase, side="right")]


def _cycle(light) -> tuple[np.ndarray, np.ndarray, int, list[str]]:
    """(durations, states, offset, colour names) of a light; ValueError naming what is wrong."""
    cycle = getattr(light, "traffic_light_cycle", None)
    elements = list(getattr(cycle, "cycle_elements", None) or [])
    if not elements:
        raise ValueError("no cycle")
    durations, states = [], []
    for el in elements:
        colour = str(getattr(el.state, "value", el.state))
        if colour not in STATES:
            raise ValueError(f"cycle colour {colour!r} unknown")
        d = el.duration
        if not isinstance(d, (int, np.integer)) or d <= 0:
            raise ValueError(f"cycle duration {d!r} is not a positive number of time steps")
        durations.append(int(d))
        states.append(int(STATES[colour]))
    offset = getattr(cycle, "time_offset", 0) or 0
    colours = [str(getattr(el.state, "value", el.state)) for el in elements]
    return np.array(durations, np.int64), np.array(states, np.int64), int(offset), colours


def _stop_line(lanelet, lane_ids: tuple[int, ...]) -> tuple[np.ndarray, str]:
    sl = getattr(lanelet, "stop_line", None)
    start, end = getattr(sl, "start", None), getattr(sl, "end", None)
    if start is not None and end is not None:
        line = np.array([np.asarray(start, float)[:2], np.asarray(end, float)[:2]])
        if np.all(np.isfinite(line)) and np.linalg.norm(line[1] - line[0]) > 0.1:
            return line, "stop line"
    return np.array([np.asarray(lanelet.left_vertices[-1], float)[:2],
                     np.asarray(lanelet.right_vertices[-1], float)[:2]]), "lanelet end"


def traffic_lights(network, map_data: MapData, path: Path) -> tuple[list[ControlledLane], dict]:
    """The lanes under each light and the JSON-able record of what was imported (see the module doc)."""
    refs: dict[int, list] = {}
    for ll in network.lanelets:
        for lid in getattr(ll, "traffic_lights", None) or ():
            refs.setdefault(int(lid), []).append(ll)
    out: list[ControlledLane] = []
    imported, not_imported = [], []
    taken: set[int] = set()

    def skip(lid: int, reason: str) -> None:
        not_imported.append({"id": lid, "reason": reason})
        warnings.warn(f"{path}: traffic light {lid} not imported: {reason}", stacklevel=2)

    for light in getattr(network, "traffic_lights", None) or []:
        lid = int(light.traffic_light_id)
        direction = str(getattr(light.direction, "value", light.direction))

        if getattr(light, "active", True) is False:
            skip(lid, "inactive")
            continue
        try:
            durations, states, offset, colours = _cycle(light)
        except ValueError as exc:
            skip(lid, str(exc))
            continue
        if not refs.get(lid):
            skip(lid, "no lanelet references it")
            continue
        turns = DIRECTION_TURNS.get(direction, None)
        lanes: list[int] = []
        for ll in refs[lid]:
            if ll.lanelet_id not in map_data.lanes:
                continue
            controlled = (ll.lanelet_id,) if turns is None else tuple(
                s for s in map_data.lanes[ll.lanelet_id].successors
                if turn_of(map_data.lanes[s].centerline, u_turn=False) in turns)
            line, source = _stop_line(ll, controlled)
            for lane in controlled:
                if lane in taken:
                    skip(lid, f"lane {lane} already has a light")
                    continue
                taken.add(lane)
                lanes.append(lane)
                out.append(ControlledLane(lid, lane, StopLine(id=lane, line=line, lane_ids=(lane,)), durations,
                                          states, offset))
        if not lanes:
            if not any(r["id"] == lid for r in not_imported):
                skip(lid, f"direction {direction!r} matches no lane it could control")
            continue
        imported.append({"id": lid, "lanes": lanes, "direction": direction, "stop_line": source,
                         "cycle": [[c, int(d)] for c, d in zip(colours, durations)], "time_offset_steps": offset})
    return out, {"imported": imported, "not_imported": not_imported}


def light_timeline(lanes: list[ControlledLane], num_frames: int, pad: int, dt_src: float) -> LightTimeline:
    """States `(num_frames, L)` on the 0.1 s grid; frame g is source time step round((g - pad)·DT / dt_src)."""
    if not lanes:
        return LightTimeline(np.zeros(0, np.int64), np.zeros((num_frames, 0), np.int64))
    steps = np.round((np.arange(num_frames) - pad) * DT / dt_src).astype(np.int64)
    order = sorted(lanes, key=lambda c: c.lane_id)
    states = np.stack([cycle_states(c.durations, c.states, c.time_offset, steps) for c in order], axis=1)
    return LightTimeline(np.array([c.lane_id for c in order], np.int64), states)
