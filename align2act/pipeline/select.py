"""Choose the executed plan among executable candidates, scored alike (PDM-Closed's scorer, Mosaic's verifier).

Every candidate is a finished plan on the plan grid (what the tracker would be handed): the LLM's proposal
after shield and MPC, the same without the MPC, and the rule proposals with and without the MPC. Each is
first run forward through nuPlan's tracker and bicycle from the ego's current state (`sim.batch_tracking`,
PDM-Closed's forward simulation), so what is scored is where the ego would go, lag and overshoot included.
The simulated trajectories are scored together by the shield's CLS-like scorer (`shield.score_proposals`:
multiplicative safety gates x weighted progress, TTC, speed limit and comfort), so what is checked is what
is executed, and the best one runs. The LLM's candidate wins near ties (within `llm_margin`): the model
keeps the decisions the rules cannot make, and the rules bound how much an LLM mistake can cost.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import shield

from ..core.config import setting, validate
from ..sim.batch_tracking import track_poses


@dataclass(frozen=True)
class SelectionConfig:
    enabled: bool = True
    llm_margin: float = setting(0.02, ge=0, le=1)  # score the LLM's candidate may trail the best rule one by
    include_unsmoothed: bool = True  # the shield's trajectory of the LLM proposal without the MPC is one too
    score_dt: float = setting(0.2, gt=0, le=1)  # s between scored poses (the candidates are smooth)
    # the family (MPC-smoothed or not) executed at the last step stays unless the other beats it by more
    # than this. Scoring plans as they are, flipping between differently blended paths let the tracker's lag
    # build up (a right turn left the road); with the forward simulation the scorer sees that lag itself,
    # and any stickiness only keeps a slower family (docs/measurements.md)
    switch_margin: float = setting(0.0, ge=0, le=1)
    forward_simulation: bool = True  # score the tracked ego's trajectory (else the plans' own poses)

    def __post_init__(self) -> None:
        validate(self)


@dataclass
class Candidate:
    name: str  # e.g. llm+mpc, llm, rules+mpc, rules
    source: str  # llm | rules
    poses: np.ndarray  # (T, 3) global rear-axle poses on the plan grid (t = 0 ... 8 s)
    speeds: np.ndarray | None


@dataclass
class Selection:
    index: int
    names: tuple[str, ...]
    totals: np.ndarray  # (K,) scores
    progress: np.ndarray  # (K,) progress terms

    @property
    def name(self) -> str:
        return self.names[self.index]

    def summary(self) -> str:
        return ", ".join(f"{n} {s:.3f}" for n, s in zip(self.names, self.totals))


def select_candidate(prep: shield.PreparedScene, plan_times: np.ndarray, candidates: list[Candidate],
                     shield_config: shield.ShieldConfig, config: SelectionConfig = SelectionConfig(),
                     previous: str | None = None, state: np.ndarray | None = None) -> Selection:
    """Score `candidates` (at least one) on `plan_times (T,)` and pick: the best LLM candidate when it
    scores above zero and within `llm_margin` of the best rule candidate, else the best candidate; the
    candidates of the family of `previous` (the last step's choice: MPC-smoothed or not) get `switch_margin`
    on top. Ties go to the earlier candidate in the list. With `state (11,)`, the ego's current state, and
    `config.forward_simulation`, the candidates are scored as the tracker would execute them."""
    step = max(1, int(round(config.score_dt / float(plan_times[1] - plan_times[0]))))
    idx = np.arange(step, len(plan_times), step)
    poses = np.stack([c.poses for c in candidates])
    if config.forward_simulation and state is not None:
        poses = track_poses(state, poses, len(plan_times) - 1)
    poses = poses[:, idx]
    scores = shield.score_proposals(prep, plan_times[idx], poses, shield_config)
    total = np.where(np.isfinite(scores.total), scores.total, -1.0)
    raw = total
    names = tuple(c.name for c in candidates)
    if previous is not None:
        same = np.array([_smoothed(n) == _smoothed(previous) for n in names])
        total = total + config.switch_margin * (same & (total > 0))
    is_llm = np.array([c.source == "llm" for c in candidates])
    best = int(np.argmax(total))
    if is_llm.any() and not is_llm.all():
        li = int(np.flatnonzero(is_llm)[np.argmax(total[is_llm])])
        ri = int(np.flatnonzero(~is_llm)[np.argmax(total[~is_llm])])
        best = li if total[li] > 0 and total[li] >= total[ri] - config.llm_margin else ri
    return Selection(best, names, raw, scores.progress)


def _smoothed(name: str) -> bool:
    return name.endswith("+mpc")
