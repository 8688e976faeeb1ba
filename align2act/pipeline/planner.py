"""The Align2Act planner: proposal (LLM, or the rule fallback) -> shield -> MPC -> Plan.

Each stage can be switched off by config. The LLM replans every `replan_every` steps; in between, the
last proposal is re-anchored: its poses stay where they are in the world and its times shift by the time
elapsed, so shield and MPC see a proposal that starts now.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import mpc
import shield

from ..frames import poses_from_frame, poses_to_frame
from ..planning import PLAN_DT, PLAN_HORIZON_S, Plan, Planner
from ..scene import Scene
from .config import PipelineConfig, load_pipeline_config
from .shield_adapter import scene_to_shield

PLAN_TIMES = PLAN_DT * np.arange(int(round(PLAN_HORIZON_S / PLAN_DT)) + 1)  # 0 .. 8 s


@dataclass
class _Anchored:
    """A proposal in the global frame with absolute times (s since the scenario start)."""

    times: np.ndarray
    poses: np.ndarray
    maneuver: str
    chain_text: str
    source: str  # llm | rules


def route_maneuver(scene: Scene) -> str:
    """The maneuver the route itself asks for (what a rule proposal along it announces): a lane change
    where the route moves to a neighbouring lane, a turn where it takes a turning connector ahead."""
    from ..llm.prompt import route_context  # torch-free: the prompt's own reading of the route

    mission = route_context(scene).mission
    for words, maneuver in (("change to the left", "change_lane_left"), ("change to the right", "change_lane_right"),
                            ("turn left", "turn_left"), ("turn right", "turn_right")):
        if mission.startswith(words):
            return maneuver
    return "follow_lane"


class Align2ActPlanner(Planner):
    name = "align2act"

    def __init__(self, config: str | Path | dict | PipelineConfig | None = None, proposer=None):
        self.config = load_pipeline_config(config)
        self.rules_config = self.config.shield
        k = self.config.mpc_error_blend_curvature
        if self.config.mpc.enabled and k > 0 and self.rules_config.proposals.error_blend_curvature <= 0:
            # The rule proposals take the ego's lateral error out fast, for nuPlan's lagging LQR tracker (the
            # `rules` planner). An MPC tracks such a path faithfully and brakes to do so within its
            # lateral-acceleration bound: behind the MPC the blend is kept within k of curvature instead
            # (measured on one scenario per type, k = 0.1: CLS-NR 97.6 -> 98.8).
            self.rules_config = dataclasses.replace(
                self.rules_config, proposals=dataclasses.replace(self.rules_config.proposals, error_blend_curvature=k))
        self.shield = shield.Shield(self.rules_config) if self.config.shield.enabled else None
        self.smoother = mpc.make_smoother(self.config.mpc) if self.config.mpc.enabled else None
        self._proposer = proposer
        self._last: _Anchored | None = None
        self._last_llm_iteration: int | None = None
        self.stats = {"llm_calls": 0, "parse_failures": 0, "rule_fallbacks": 0, "shield_interventions": 0,
                      "mpc_fallbacks": 0}

    # -- stages ------------------------------------------------------------------------------------

    def _get_proposer(self):
        if self._proposer is None:
            from ..llm.default import load_default_proposer  # torch is imported only here

            c = self.config.llm
            self._proposer = load_default_proposer(model=c.model, adapter=c.adapter, generation=c.generation,
                                                   prompt=c.prompt, dtype=c.dtype)
        return self._proposer

    def _rules_proposal(self, scene: Scene, inputs) -> _Anchored:
        best = shield.plan_with_rules(inputs.ego, inputs.map, inputs.agents, inputs.lights, self.rules_config)
        return _Anchored(scene.time_s + best.times, best.poses, route_maneuver(scene), "", "rules")

    def _llm_proposal(self, scene: Scene) -> _Anchored | None:
        result = self._get_proposer().propose(scene)
        self.stats["llm_calls"] += 1
        if not result.ok:
            self.stats["parse_failures"] += 1
            return None
        p = result.proposal
        poses = poses_from_frame(p.poses, scene.ego.pose)
        return _Anchored(scene.time_s + np.asarray(p.times), poses, p.maneuver, result.generation.text, "llm")

    def _proposal(self, scene: Scene, inputs) -> _Anchored:
        c = self.config.llm
        # A failed answer is not retried at every step (that would make a bad model the most expensive
        # one): the rule proposal covers the steps until the next LLM call is due.
        due = self._last_llm_iteration is None or scene.iteration - self._last_llm_iteration >= c.replan_every
        if c.enabled and due:
            proposal = self._llm_proposal(scene)
            self._last_llm_iteration = scene.iteration
            if proposal is not None:
                return proposal
        if c.enabled and not due and self._last is not None and self._last.source == "llm":
            ahead = self._last.times > scene.time_s + 1e-6
            if ahead.sum() >= 2:  # re-anchor the last LLM proposal: drop what is past
                return _Anchored(self._last.times[ahead], self._last.poses[ahead], self._last.maneuver,
                                 self._last.chain_text, self._last.source)
        self.stats["rule_fallbacks"] += int(c.enabled)
        return self._rules_proposal(scene, inputs)

    # -- the planner -------------------------------------------------------------------------------

    def plan(self, scene: Scene) -> Plan:
        t0 = time.perf_counter()
        inputs = scene_to_shield(scene)
        t1 = time.perf_counter()
        proposal = self._proposal(scene, inputs)
        self._last = proposal
        t2 = time.perf_counter()
        rel_times = proposal.times - scene.time_s
        times, poses, info = rel_times, proposal.poses, {"source": proposal.source, "chain": proposal.chain_text}
        if self.shield is not None:
            result = self.shield.check_and_correct(inputs.ego, shield.Proposal(rel_times, poses, proposal.maneuver),
                                                   inputs.agents, inputs.lights, inputs.map)
            times, poses = result.times, result.poses
            info.update(shield_level=result.level.name.lower(), shield_step=result.chain_step)
            self.stats["shield_interventions"] += int(result.changed)
        t3 = time.perf_counter()
        plan_poses, speeds = self._smooth(scene, times, poses, info)
        t4 = time.perf_counter()
        info["stage_s"] = {"adapter": t1 - t0, "proposal": t2 - t1, "shield": t3 - t2, "mpc": t4 - t3}
        info["runtime_s"] = t4 - t0
        return Plan(PLAN_TIMES.copy(), plan_poses, speeds, info=info)

    def _smooth(self, scene: Scene, times: np.ndarray, poses: np.ndarray, info: dict) -> tuple[np.ndarray, np.ndarray | None]:
        """MPC in the ego frame (small, well-scaled numbers); resampling when the MPC is off or fails."""
        ego = scene.ego
        local = poses_to_frame(poses, ego.pose)
        if self.smoother is not None:
            res = self.smoother.solve(mpc.Reference(times, local),
                                      mpc.InitialState(0.0, 0.0, 0.0, ego.speed, ego.acceleration, ego.steering))
            info.update(mpc_status=res.status, mpc_fallback=res.fallback)
            self.stats["mpc_fallbacks"] += int(res.fallback)
            if not res.fallback and len(res.times) >= 2 and res.times[-1] >= PLAN_HORIZON_S - 1e-6:
                out = np.column_stack([np.interp(PLAN_TIMES, res.times, res.states[:, i]) for i in range(4)])
                return poses_from_frame(out[:, :3], ego.pose), np.maximum(out[:, 3], 0.0)
        # Resample the shield's trajectory onto the plan grid, starting at the current pose.
        t = np.concatenate([[0.0], times])
        p = np.concatenate([np.zeros((1, 3)), local])
        heading = np.unwrap(p[:, 2])
        out = np.column_stack([np.interp(PLAN_TIMES, t, p[:, 0]), np.interp(PLAN_TIMES, t, p[:, 1]),
                               np.interp(PLAN_TIMES, t, heading)])
        return poses_from_frame(out, ego.pose), None
