"""Between LLM calls the last proposal is re-anchored on the model's own grid from now (16 poses, 0.5 s
apart): the shield checks it, never rejects it for its shape."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

import shield
from align2act.llm.chain import Chain, parse, render
from align2act.llm.prompt import build_prompt
from align2act.pipeline import Align2ActPlanner
from align2act.pipeline.planner import _Anchored
from align2act.pipeline.verify import nominal_poses
from align2act.scenarios.registry import get_scenario
from align2act.sim.simulator import simulate


class CruiseProposer:
    """Writes a plain follow-the-lane chain and the route's path at the limit, through the real prompt and parser
    (it stands in for a model; the stage under test is the re-anchoring)."""

    def __init__(self):
        self.calls = 0

    def propose(self, scene):
        self.calls += 1
        text = render(Chain("follow_lane", "keep", (), "none", None, "below", "keep", "proceed"),
                      nominal_poses(scene, scene.speed_limit), "ego")
        return SimpleNamespace(proposal=parse(text, "ego"), ok=True, prompt=build_prompt(scene),
                               generation=SimpleNamespace(text=text))


def test_re_anchored_proposal_keeps_the_path_and_the_grid():
    t = 0.5 * np.arange(1, 17)
    poses = np.column_stack([10.0 * t, 0.1 * t ** 2, np.full(16, 0.3)])
    issued = _Anchored(100.0 + t, poses, shield.Maneuver.FOLLOW_LANE, "", "llm", None, 100.0)
    same = issued.at(100.0)
    np.testing.assert_allclose(same.times, issued.times)
    np.testing.assert_allclose(same.poses, poses, atol=1e-12)
    later = issued.at(100.7)
    np.testing.assert_allclose(later.times, 100.7 + t)
    inside = later.times <= issued.times[-1]
    np.testing.assert_allclose(later.poses[inside, 0], 10.0 * (later.times[inside] - 100.0), atol=1e-9)
    # beyond its end: continued at the last segment's velocity, heading held
    vel = (poses[-1, :2] - poses[-2, :2]) / 0.5
    np.testing.assert_allclose(later.poses[-1, :2], poses[-1, :2] + 0.7 * vel, atol=1e-9)
    assert abs(later.poses[-1, 2] - 0.3) < 1e-12 and later.issued_s == 100.7


def test_between_llm_calls_the_shield_never_rejects_the_proposal_for_its_shape():
    sc = get_scenario("handbuilt/straight_lead_car")
    model = CruiseProposer()
    planner = Align2ActPlanner("default", proposer=model)
    h = simulate(sc, planner, mode="nonreactive")
    steps = [p for p in h.plans if p is not None]
    assert model.calls >= 3 and len(steps) > 2 * model.calls        # re-anchored steps between the calls
    assert not any("pose_count" in (p.info.get("shield_step") or "") for p in steps)
    assert all(len(p.info["proposal_poses"]) == 16 for p in steps if p.info["source"] == "llm")
    assert sum(p.info["source"] == "llm" for p in steps) > 0.8 * len(steps)
