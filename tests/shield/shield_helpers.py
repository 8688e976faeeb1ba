import sys
from pathlib import Path

# tests/ is on sys.path (rootdir conftest), so tests/shield/ would shadow the real `shield` package as a
# namespace package: put the repository root first so `import shield` finds /work/main/shield.
_REPO = str(Path(__file__).resolve().parents[2])
if _REPO not in sys.path:
    sys.path.insert(0, _REPO)
if "shield" in sys.modules and getattr(sys.modules["shield"], "__file__", None) is None:
    del sys.modules["shield"]

import numpy as np
import pytest
import shapely

from shield import (Agents, EgoSpec, LaneBoundary, LightState, Map, Proposal, Route, ShieldConfig,
                    TrafficLights)

H = 0.1 * np.arange(1, 81)


def straight(v=10.0, n=16, dt=0.5, y=0.0):
    t = dt * np.arange(1, n + 1)
    return t, np.stack([v * t, np.full(n, y), np.zeros(n)], axis=1)


def one_agent(x, y=0.0, vx=0.0, size=(4.5, 2.0), typ=0, heading=0.0):
    boxes = np.zeros((1, H.size, 3))
    boxes[0, :, 0] = x + vx * H
    boxes[0, :, 1] = y
    boxes[0, :, 2] = heading
    return Agents(np.array([7]), np.array([typ]), np.array([size], float), boxes, H)


def road_map(limit=13.0):
    cl = np.stack([np.linspace(-50, 250, 301), np.zeros(301)], axis=1)
    bnds = [LaneBoundary(cl + [0, 1.75], True), LaneBoundary(cl - [0, 1.75], True),
            LaneBoundary(cl + [0, 5.25], False), LaneBoundary(cl - [0, 1.75 + 0.0 + 3.5], False)]
    return Map(Route(cl, np.full(301, limit)), bnds, shapely.box(-50, -5.25, 250, 5.25))


def red_light(x=60.0, states=None):
    st = np.full((1, H.size), LightState.RED) if states is None else np.asarray(states)[None]
    return TrafficLights(np.array([[[x, -1.75], [x, 1.75]]]), st, H, np.array([True]))


