"""Read nuPlan's metric test scenes (JSON, `../shared/fixtures/nuplan-metrics/`) into our arrays.

A scene holds the ego (rear axle pose, body-frame velocity and acceleration, time in µs) at the current
step plus `ego_future_states`, and the tracked objects of each step (`world`, `world_future_states`).
nuPlan reads vehicles, pedestrians and bicycles only (not `genericobjects`), a box `size` as
[width, length], and gives every agent a velocity of `speed` along the global x axis — only its
magnitude is used by the metrics; we put it along the box heading.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from align2act.types import AgentType

FIXTURES = Path(__file__).resolve().parents[2] / ".." / "shared" / "fixtures" / "nuplan-metrics"
_LABELS = {"vehicles": AgentType.VEHICLE, "pedestrians": AgentType.PEDESTRIAN, "bicycles": AgentType.BICYCLE}


@dataclass
class FixtureScene:
    name: str
    times: np.ndarray  # (S,) s
    ego_states: np.ndarray  # (S, 11)
    agent_ids: np.ndarray
    agent_types: np.ndarray
    agent_sizes: np.ndarray  # (N, 2) [length, width]
    agent_states: np.ndarray  # (S, N, 5)
    agent_valid: np.ndarray  # (S, N)
    expected: dict
    raw: dict

    def statistic(self, kind: str, index: int = 0):
        """The index-th expected statistic of a type (e.g. "COUNT", 2)."""
        values = [v for t, v in self.expected["statistics"] if t == kind]
        return values[index]


def load(relative: str) -> FixtureScene:
    path = FIXTURES / relative
    scene = json.loads(path.read_text())
    egos = [scene["ego"], *scene.get("ego_future_states", [])]
    worlds = [scene["world"], *scene.get("world_future_states", [])]
    ego = np.zeros((len(egos), 11))
    for i, e in enumerate(egos):
        ego[i, :3] = e["pose"]
        ego[i, 3:5] = e["velocity"]
        ego[i, 5:7] = e["acceleration"]
    times = np.array([e["time_us"] for e in egos], dtype=np.float64) * 1e-6
    tracks: dict[int, tuple[AgentType, list[float]]] = {}
    for world in worlds:
        for label, agent_type in _LABELS.items():
            for obj in world.get(label, []):
                tracks.setdefault(int(obj["id"]), (agent_type, obj["box"].get("size", [0.5, 0.5])))
    ids = np.array(sorted(tracks), dtype=np.int64)
    col = {int(i): c for c, i in enumerate(ids)}
    states = np.zeros((len(egos), len(ids), 5))
    valid = np.zeros((len(egos), len(ids)), dtype=bool)
    for k, world in enumerate(worlds):
        for label in _LABELS:
            for obj in world.get(label, []):
                j = col[int(obj["id"])]
                x, y, h = obj["box"]["pose"]
                states[k, j] = [x, y, h, obj["speed"] * np.cos(h), obj["speed"] * np.sin(h)]
                valid[k, j] = True
    sizes = np.array([[tracks[int(i)][1][1], tracks[int(i)][1][0]] for i in ids]).reshape(-1, 2)
    types = np.array([int(tracks[int(i)][0]) for i in ids], dtype=np.int64)
    return FixtureScene(path.stem, times, ego, ids, types, sizes, states, valid, scene["expected"], scene)
