"""The Align2Act planner: proposal (LLM, or the rule fallback) -> shield -> MPC -> Plan.

Each stage can be switched off by config. The LLM replans every `replan_every` steps; in between, the
last proposal is re-anchored: its path stays where it is in the world, sampled on the model's own time grid
from now (16 poses, 0.5 s apart), so shield and MPC see a proposal of the shape they accept that starts now.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import mpc
import shield

from ..core.frames import wrap_angle
from ..frames import poses_from_frame, poses_to_frame
from ..llm.chain import SHIELD_MANEUVER
from ..planning import FALLBACK_COUNTERS, PLAN_DT, PLAN_HORIZON_S, PLAN_TIMES, Plan, Planner
from ..scene import Scene
from .config import PipelineConfig, load_pipeline_config
from .select import Candidate, select_candidate
from .shield_adapter import scene_to_shield
from .verify import Verification, passing_lane_changes, verify_chain

_PROPOSERS: dict[str, object] = {}  # loaded LLM proposers of this process, by what defines them (_get_proposer)


@dataclass
class _Anchored:
    """A proposal in the global frame with absolute times (s since the scenario start)."""

    times: np.ndarray
    poses: np.ndarray
    maneuver: shield.Maneuver
    chain_text: str
    source: str  # llm | rules
    verification: Verification | None = None  # the chain's claims against the scene (LLM proposals)
    issued_s: float = 0.0  # when it was proposed (its times minus this: the proposer's own time grid)

    def at(self, now: float) -> _Anchored:
        """The same proposal re-anchored at time `now`: its grid from now, the path interpolated in time and,
        beyond its last pose, continued at its last velocity (a 16-pose, 8 s proposal issued 0.7 s ago covers
        only 7.3 s more: the shield takes 16 or 80 poses, not 15)."""
        t = now + (self.times - self.issued_s)
        last = self.times[-1]
        heading = np.unwrap(self.poses[:, 2])
        inside = np.minimum(t, last)
        out = np.column_stack([np.interp(inside, self.times, self.poses[:, 0]),
                               np.interp(inside, self.times, self.poses[:, 1]),
                               np.interp(inside, self.times, heading)])
        vel = (self.poses[-1, :2] - self.poses[-2, :2]) / (self.times[-1] - self.times[-2])
        out[:, :2] += np.maximum(t - last, 0.0)[:, None] * vel
        out[:, 2] = wrap_angle(out[:, 2])
        return dataclasses.replace(self, times=t, poses=out, issued_s=now)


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
            # (the measurement that chose k: docs/measurements.md).
            self.rules_config = dataclasses.replace(
                self.rules_config, proposals=dataclasses.replace(self.rules_config.proposals, error_blend_curvature=k))
        pc = self.rules_config.proposals
        self.rules_config = dataclasses.replace(self.rules_config, proposals=dataclasses.replace(
            pc, pass_blocked=pc.pass_blocked or self.config.pass_blocked,
            occluder_caution=pc.occluder_caution or self.config.occluder_caution))
        # what the `rules` planner runs (no MPC blend, no passing, no occluder caution) ...
        self.base_rules_config = self.config.shield
        # ... and the scorer of the selection: the `rules` planner's, cautious of occluders as the pipeline is
        self.select_config = dataclasses.replace(self.base_rules_config, proposals=dataclasses.replace(
            self.base_rules_config.proposals, occluder_caution=self.rules_config.proposals.occluder_caution))
        self.shield = shield.Shield(self.rules_config) if self.config.shield.enabled else None
        self.smoother = mpc.make_smoother(self.config.mpc) if self.config.mpc.enabled else None
        # one smoother per proposal source: each warm-starts from its own plan of the step before (the LLM's
        # and the rule proposal are different paths; one shared warm start linearised each about the other)
        self._smoothers: dict[str, object] = {}
        self._proposer = proposer
        self._last: _Anchored | None = None
        self._llm_anchor: _Anchored | None = None  # the last LLM proposal as it was issued
        self._last_llm_iteration: int | None = None
        self._selected: str | None = None  # the candidate executed at the last step
        self._prep: tuple | None = None  # (the step's shield inputs, their PreparedScene)
        self._rules: tuple | None = None  # (the step's shield inputs, its rule plans: see _rule_plans)
        # counters over the planner's life; FALLBACK_COUNTERS are its last-resort paths (each step's own are
        # also listed in Plan.info["fallbacks"])
        self.stats = {"steps": 0, "llm_calls": 0, "shield_interventions": 0, "llm_selected": 0,
                      "llm_selected_as_proposed": 0, "llm_candidate_steps": 0, "chain_claims": 0,
                      "chain_claims_false": 0, "unsupported_caution": 0, **dict.fromkeys(FALLBACK_COUNTERS, 0)}
        self._step_fallbacks: list[str] = []

    def initialize(self, initialization) -> None:
        super().initialize(initialization)
        # a new scenario: nothing of the last one carries over (a reused planner plans as a fresh one)
        self._last, self._llm_anchor, self._last_llm_iteration, self._selected = None, None, None, None
        for smoother in self._smoothers.values():  # nor the MPC's warm start
            smoother.reset()
        if self.config.llm.enabled:
            # the model is loaded here, not in the first step: a step time limit would otherwise cut the
            # loading short, and every step would start it again
            self._get_proposer()

    # -- stages ------------------------------------------------------------------------------------

    def _get_proposer(self):
        if self._proposer is None:
            c = self.config.llm
            # one load per process for each model setup: a planner built per scenario (evaluate) does not load
            # the model again. The proposer keeps no per-scenario state (its generator only the KV cache of
            # the fixed instruction prefix, which is the same for every scenario).
            key = repr((c.model, c.adapter, c.dtype, c.generation, sorted(c.prompt.items())))
            if key not in _PROPOSERS:
                from ..llm.default import load_default_proposer  # torch is imported only here

                _PROPOSERS[key] = load_default_proposer(model=c.model, adapter=c.adapter, generation=c.generation,
                                                        prompt=c.prompt, dtype=c.dtype)
            self._proposer = _PROPOSERS[key]
        return self._proposer

    def _rules_proposal(self, scene: Scene, inputs) -> _Anchored:
        best = self._rule_plans(inputs)[0]
        # a plan into the next lane (passing a blocked one, or back) announces the lane change to the shield
        maneuver = best.lane_change or scene.route_maneuver.maneuver
        return _Anchored(scene.time_s + best.times, best.poses, maneuver, "", "rules")

    def _llm_proposal(self, scene: Scene, inputs) -> _Anchored | None:
        result = self._get_proposer().propose(scene)
        self.stats["llm_calls"] += 1
        # what the report shows of this call (align2act/reporting): its stage times and, below, its claims
        self._call = {"llm_call": True, "llm_parsed": result.ok, "llm_stage_s": {
            "prompt": getattr(result, "prompt_s", 0.0), "llm": getattr(getattr(result, "generation", None), "seconds",
                                                                        0.0), "parse": getattr(result, "parse_s", 0.0)}}
        if not result.ok:
            self._count("parse_failures")
            return None
        p = result.proposal
        poses = poses_from_frame(p.poses, scene.ego.pose)
        verification = None
        prompt = getattr(result, "prompt", None)
        if prompt is not None and p.chain is not None:  # a model without the chain makes no claims
            verification = verify_chain(scene, p.chain, prompt.agent_ids, p.poses,
                                        lane_changes=self._passing_lane_changes(inputs))
            self._call["verification"] = verification.to_dict()
            self.stats["chain_claims"] += len(verification.checks)
            self.stats["chain_claims_false"] += len(verification.mismatches)
            self.stats["unsupported_caution"] += int(verification.unsupported)
        # the model's maneuver is a token of the chain's closed vocabulary (chain.MANEUVERS), checked by its
        # parser; without the chain the shield is told the route's
        maneuver = scene.route_maneuver.maneuver if p.chain is None else \
            shield.Maneuver.parse(SHIELD_MANEUVER.get(p.maneuver, p.maneuver))
        return _Anchored(scene.time_s + np.asarray(p.times), poses, maneuver,
                         result.generation.text, "llm", verification, scene.time_s)

    def _proposal(self, scene: Scene, inputs) -> _Anchored:
        c = self.config.llm
        # A failed answer is not retried at every step (that would make a bad model the most expensive
        # one): the rule proposal covers the steps until the next LLM call is due.
        due = self._last_llm_iteration is None or scene.iteration - self._last_llm_iteration >= c.replan_every
        if c.enabled and due:
            proposal = self._llm_proposal(scene, inputs)
            self._last_llm_iteration = scene.iteration
            self._llm_anchor = proposal     # re-anchored from this one (not from its re-anchored copies)
            if proposal is not None:
                return proposal
        if c.enabled and not due and self._last is not None and self._last.source == "llm":
            issued = self._llm_anchor
            if issued is not None and (issued.times > scene.time_s + 1e-6).sum() >= 2:
                return issued.at(scene.time_s)   # the last LLM proposal, from now (see _Anchored.at)
        if c.enabled:
            self._count("rule_fallbacks")
        return self._rules_proposal(scene, inputs)

    def _passing_lane_changes(self, inputs) -> tuple[str, ...]:
        """passing_lane_changes at this step (none without the shield)."""
        if self.shield is None:
            return ()
        return passing_lane_changes(self._prepared(inputs), self.rules_config)

    def _prepared(self, inputs) -> shield.PreparedScene:
        """The step's scene in the shield's array form, built once and shared by the rule proposals and the
        selection's scorer (its caches are per scene, not per trajectory)."""
        if self._prep is None or self._prep[0] is not inputs:
            self._prep = (inputs, shield.PreparedScene(inputs.ego, inputs.agents, inputs.lights, inputs.map))
        return self._prep[1]

    def _rule_plans(self, inputs) -> list:
        """The step's rule plans: behind the MPC (rules_config) and, when the selection runs, the `rules` plan
        it compares them with (base_rules_config); both from one rollout."""
        if self._rules is None or self._rules[0] is not inputs:
            cfgs = [self.rules_config]
            if self.shield is not None and self.config.selection.enabled:
                cfgs.append(self.base_rules_config)
            self._rules = (inputs, shield.plan_with_rules_multi(self._prepared(inputs), cfgs))
        return self._rules[1]

    def _count(self, counter: str) -> None:
        self.stats[counter] += 1
        self._step_fallbacks.append(counter)

    # -- the planner -------------------------------------------------------------------------------

    def plan(self, scene: Scene) -> Plan:
        t0 = time.perf_counter()
        self._step_fallbacks = []
        self._call = {}
        inputs = scene_to_shield(scene)
        t1 = time.perf_counter()
        proposal = self._proposal(scene, inputs)
        self._last = proposal
        t2 = time.perf_counter()
        info = {"source": proposal.source, "chain": proposal.chain_text, **self._call,
                "proposal_poses": proposal.poses}
        if proposal.verification is not None:
            info["chain_check"] = proposal.verification.chain_line()
        stage = {"adapter": t1 - t0, "proposal": t2 - t1, "shield": 0.0, "mpc": 0.0}
        candidates = self._execute(scene, inputs, proposal, info, stage)
        self.stats["steps"] += 1
        sel_cfg = self.config.selection
        if self.shield is not None and sel_cfg.enabled:
            t5 = time.perf_counter()
            if proposal.source == "llm":
                self.stats["llm_candidate_steps"] += 1
                if proposal.verification is not None and proposal.verification.unsupported:
                    # caution resting on claims the scene does not back is not executed on those claims
                    candidates = []
                    info["chain_check"] += " -> not executed"
                candidates += self._execute(scene, inputs, self._rules_proposal(scene, inputs), {}, stage)
            prep = self._prepared(inputs)
            best = self._rule_plans(inputs)[1]
            candidates.append(Candidate("rules", "rules", np.concatenate([scene.ego.pose[None], best.poses]),
                                        np.concatenate([[scene.ego.speed], best.speeds])))
            sel = select_candidate(prep, PLAN_TIMES, candidates, self.select_config, sel_cfg, self._selected,
                                   scene.ego.state)
            self._selected = sel.name
            chosen = candidates[sel.index]
            info.update(selected=sel.name, candidates=sel.summary(), source=chosen.source)
            stage["select"] = time.perf_counter() - t5
        else:
            chosen = candidates[0]
        # the executed plan is the LLM's (chosen by the selection, or the only candidate without it) ...
        self.stats["llm_selected"] += int(chosen.source == "llm")
        # ... and not replaced inside the shield by a rule proposal or a stop (no shield: as proposed)
        self.stats["llm_selected_as_proposed"] += int(chosen.source == "llm" and info.get("shield_level", "none") in
                                                      ("none", "retime", "pull_back"))
        info["stage_s"] = stage
        info["runtime_s"] = time.perf_counter() - t0
        info["fallbacks"] = list(self._step_fallbacks)
        return Plan(PLAN_TIMES.copy(), chosen.poses, chosen.speeds, info=info)

    def _execute(self, scene: Scene, inputs, proposal: _Anchored, info: dict, stage: dict) -> list[Candidate]:
        """Shield and MPC on one proposal: the smoothed plan first, then (when the MPC ran and the selection
        wants it) the shield's trajectory resampled onto the plan grid."""
        t0 = time.perf_counter()
        times, poses = proposal.times - scene.time_s, proposal.poses
        if self.shield is not None:
            candidate = shield.CandidateTrajectory(times, poses, proposal.maneuver)
            result = self.shield.check_and_correct(inputs.ego, candidate, inputs.agents, inputs.lights, inputs.map,
                                                   prep=self._prepared(inputs))
            times, poses = result.times, result.poses
            info.update(shield_level=result.level.name.lower(), shield_step=result.chain_step,
                        shielded_poses=result.poses)
            self.stats["shield_interventions"] += int(result.changed)
            if result.errors:  # the shield's own code raised: its last-resort stop was returned
                self._count("shield_exceptions")
                info["shield_errors"] = list(result.errors)
            if result.level == shield.InterventionLevel.EMERGENCY:
                self._count("emergency_stops")
        t1 = time.perf_counter()
        out = []
        smoothed = self._mpc(scene, times, poses, info, proposal.source)
        if smoothed is not None:
            out.append(Candidate(f"{proposal.source}+mpc", proposal.source, *smoothed))
        # the rule proposals behind the MPC blend the lateral error out gently, which the tracker alone does
        # not follow well: their unsmoothed form is never a candidate (the `rules` plan stands for it)
        if smoothed is None or (self.config.selection.include_unsmoothed and proposal.source == "llm"):
            out.append(Candidate(proposal.source, proposal.source, self._resample(scene, times, poses), None))
        stage["shield"] += t1 - t0
        stage["mpc"] += time.perf_counter() - t1
        return out

    def _smoother(self, source: str):
        if source not in self._smoothers:
            self._smoothers[source] = self.smoother if not self._smoothers else mpc.make_smoother(self.config.mpc)
        return self._smoothers[source]

    def _mpc(self, scene: Scene, times: np.ndarray, poses: np.ndarray, info: dict, source: str = "rules"):
        """MPC in the ego frame (small, well-scaled numbers): (poses, speeds) on the plan grid, or None when
        the MPC is off or fails. `source`: whose proposal (llm | rules), for its own warm start."""
        if self.smoother is None:
            return None
        ego = scene.ego
        local = poses_to_frame(poses, ego.pose)
        res = self._smoother(source).solve(mpc.Reference(times, local),
                                           mpc.InitialState(0.0, 0.0, 0.0, ego.speed, ego.acceleration, ego.steering))
        used = not res.fallback and len(res.times) >= 2 and res.times[-1] >= PLAN_HORIZON_S - 1e-6
        info.update(mpc_status=res.status, mpc_fallback=not used)
        if res.exception:  # the smoother's own guard caught an exception (or it rejected the shield's output)
            self._count("mpc_exceptions")
            info["mpc_error"] = res.exception
        if not used:
            self._count("mpc_fallbacks")
            return None
        local_poses, speeds = self._on_plan_grid(res)
        return poses_from_frame(local_poses, ego.pose), speeds

    def _on_plan_grid(self, res) -> tuple[np.ndarray, np.ndarray]:
        """The MPC's plan (ego frame) on the plan grid: poses (T, 3), speeds (T,). A plan on a coarser grid
        (e.g. N = 16 knots at 0.5 s) is rolled out with its own held inputs at the plan grid's step (the same
        bicycle: exact between knots, where a linear interpolation would cut the corners of a curve)."""
        dt = float(res.times[1] - res.times[0])
        sub = int(round(dt / PLAN_DT))
        n = PLAN_TIMES.size
        if sub > 1 and abs(sub * PLAN_DT - dt) < 1e-9:
            states = mpc.rollout(res.states[0], res.inputs, dt, self.config.mpc.vehicle, substeps=sub)
            states[:, 2] = wrap_angle(states[:, 2])
            if states.shape[0] >= n:  # on the plan grid itself (its times are PLAN_TIMES': np.interp's identity)
                return states[:n, :3].copy(), np.maximum(states[:n, 3], 0.0)
            times = PLAN_DT * np.arange(states.shape[0])
        else:
            states, times = res.states, res.times
        out = np.column_stack([np.interp(PLAN_TIMES, times, states[:, i]) for i in range(4)])
        return out[:, :3], np.maximum(out[:, 3], 0.0)

    @staticmethod
    def _resample(scene: Scene, times: np.ndarray, poses: np.ndarray) -> np.ndarray:
        """A trajectory onto the plan grid, starting at the current pose (held after its last pose)."""
        ego = scene.ego
        local = poses_to_frame(poses, ego.pose)
        t = np.concatenate([[0.0], times])
        p = np.concatenate([np.zeros((1, 3)), local])
        heading = np.unwrap(p[:, 2])
        out = np.column_stack([np.interp(PLAN_TIMES, t, p[:, 0]), np.interp(PLAN_TIMES, t, p[:, 1]),
                               np.interp(PLAN_TIMES, t, heading)])
        return poses_from_frame(out, ego.pose)
