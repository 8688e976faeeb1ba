"""Open-loop evaluation of a model on held-out samples: ADE / FDE against the expert with the constant-
velocity baseline beside it, chain accuracy against the labels, parse-failure rate, tokens per second; with a
scene check (`check`, e.g. align2act.pipeline.faithfulness.SceneChecker), the chain's faithfulness to the
scene: per claim field the share that the scene confirms, confusion counts of light and maneuver (claimed
against the scene's), hazard precision / recall against the shield's own collision check."""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np

from .chain import POSE_TIMES, Chain, ParseFailure, Proposal, parse
from .labels import Sample
from .model import GenerationConfig, Generator


def constant_velocity_poses(speed: float) -> np.ndarray:
    """(16, 3): the ego keeps its speed and heading (ego frame)."""
    return np.column_stack([speed * POSE_TIMES, np.zeros_like(POSE_TIMES), np.zeros_like(POSE_TIMES)])


def displacement_errors(pred: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    d = np.linalg.norm(pred[:, :2] - truth[:, :2], axis=1)
    return float(d.mean()), float(d[-1])


@dataclass
class EvalReport:
    samples: int = 0
    parse_failures: int = 0
    failure_reasons: dict = field(default_factory=dict)
    ade: float = float("nan")
    fde: float = float("nan")
    cv_ade: float = float("nan")
    cv_fde: float = float("nan")
    hazard_precision: float = float("nan")
    hazard_recall: float = float("nan")
    accuracy: dict = field(default_factory=dict)  # field -> fraction equal to the label
    tokens_per_s: float = float("nan")
    ms_per_plan_p50: float = float("nan")
    # against the scene (only with a scene check): field -> share of its claims the scene confirms, how many
    # claims of it were checked, (claimed, scene) -> count for light and maneuver, hazards against the
    # shield's collision check (the agents within the hazard distance of the nominal or the model's path)
    scene_accuracy: dict = field(default_factory=dict)
    scene_claims: dict = field(default_factory=dict)
    confusion: dict = field(default_factory=dict)
    scene_hazard_precision: float = float("nan")
    scene_hazard_recall: float = float("nan")

    def lines(self) -> list[str]:
        acc = ", ".join(f"{k} {v:.2f}" for k, v in self.accuracy.items())
        out = [f"samples {self.samples}, parse failures {self.parse_failures} {self.failure_reasons or ''}",
               f"ADE {self.ade:.2f} m, FDE {self.fde:.2f} m (constant velocity: ADE {self.cv_ade:.2f}, "
               f"FDE {self.cv_fde:.2f})",
               f"hazards precision {self.hazard_precision:.2f} recall {self.hazard_recall:.2f}; accuracy: {acc}",
               f"{self.tokens_per_s:.1f} tokens/s, {self.ms_per_plan_p50:.0f} ms per plan (p50)"]
        if self.scene_claims:
            acc = ", ".join(f"{k} {self.scene_accuracy[k]:.2f} (n={n})" for k, n in self.scene_claims.items())
            out += [f"against the scene: {acc}",
                    f"hazards against the shield's check: precision {self.scene_hazard_precision:.2f} recall "
                    f"{self.scene_hazard_recall:.2f}"]
            for name, counts in self.confusion.items():
                out += confusion_table(name, counts)
        return out


def confusion_table(name: str, counts: dict) -> list[str]:
    """Markdown rows of a confusion count {(claimed, scene): n}: one row per scene value, one column per claim."""
    claimed = sorted({c for c, _ in counts})
    actual = sorted({a for _, a in counts})
    rows = [f"{name} (rows: scene, columns: claimed)", "| scene | " + " | ".join(claimed) + " |",
            "|---" * (len(claimed) + 1) + "|"]
    rows += [f"| {a} | " + " | ".join(str(counts.get((c, a), 0)) for c in claimed) + " |" for a in actual]
    return rows


CHAIN_FIELDS = ("maneuver", "speed_intent", "light", "speed_state", "lane", "action")


def evaluate(generator: Generator, samples: Iterable[Sample], frame_mode: str = "ego",
             config: GenerationConfig | None = None, chain: bool = True,
             check: Callable[[Sample, Proposal], object] | None = None) -> EvalReport:
    """`chain` False: a model that writes the trajectory only (its chain fields are not scored). `check`:
    (sample, parsed proposal) -> a Verification (align2act.pipeline.verify) of its chain against the scene."""
    rep = EvalReport()
    ade, fde, cv_ade, cv_fde, ms, toks, secs = [], [], [], [], [], 0, 0.0
    tp = fp = fn = 0
    s_tp = s_fp = s_fn = 0
    checked, confirmed = Counter(), Counter()
    confusion = {"light": Counter(), "maneuver": Counter()}
    hits = {k: 0 for k in CHAIN_FIELDS}
    parsed = 0
    for s in samples:
        rep.samples += 1
        r = generator.generate(s.prompt.instruction, s.prompt.input, config)
        ms.append(r.seconds * 1000)
        toks += r.new_tokens
        secs += r.seconds
        speed = _speed_from_input(s.prompt.input)
        a, f = displacement_errors(constant_velocity_poses(speed), s.poses)
        cv_ade.append(a)
        cv_fde.append(f)
        p = parse(r.text, frame_mode, s.prompt.route_centerline, chain=chain)
        if isinstance(p, ParseFailure):
            rep.parse_failures += 1
            key = p.reason.split(":")[0][:40]
            rep.failure_reasons[key] = rep.failure_reasons.get(key, 0) + 1
            continue
        parsed += 1
        a, f = displacement_errors(p.poses, s.poses)
        ade.append(a)
        fde.append(f)
        if p.chain is None:
            continue
        t, pos, neg = _hazard_match(p.chain, s.chain)
        tp, fp, fn = tp + t, fp + pos, fn + neg
        for k in CHAIN_FIELDS:
            hits[k] += getattr(p.chain, k) == getattr(s.chain, k)
        if check is None:
            continue
        v = check(s, p)
        for c in v.checks + ((v.action,) if v.action is not None else ()):
            checked[c.field] += 1
            confirmed[c.field] += int(c.ok)
            if c.field == "light":
                confusion["light"][(c.claimed, c.actual)] += 1
        confusion["maneuver"][(p.chain.maneuver, v.route_maneuver)] += 1
        claimed, actual = set(v.hazards_claimed), set(v.hazards_actual)
        s_tp, s_fp, s_fn = s_tp + len(claimed & actual), s_fp + len(claimed - actual), s_fn + len(actual - claimed)
    rep.ade, rep.fde = _mean(ade), _mean(fde)
    rep.cv_ade, rep.cv_fde = _mean(cv_ade), _mean(cv_fde)
    rep.hazard_precision = tp / (tp + fp) if tp + fp else float("nan")
    rep.hazard_recall = tp / (tp + fn) if tp + fn else float("nan")
    rep.accuracy = {k: v / parsed for k, v in hits.items()} if parsed and chain else {}
    rep.scene_claims = dict(checked)
    rep.scene_accuracy = {k: confirmed[k] / n for k, n in checked.items()}
    rep.confusion = {k: dict(c) for k, c in confusion.items()} if check is not None else {}
    rep.scene_hazard_precision = s_tp / (s_tp + s_fp) if s_tp + s_fp else float("nan")
    rep.scene_hazard_recall = s_tp / (s_tp + s_fn) if s_tp + s_fn else float("nan")
    rep.tokens_per_s = toks / secs if secs else float("nan")
    rep.ms_per_plan_p50 = float(np.median(ms)) if ms else float("nan")
    return rep


def _hazard_match(pred: Chain, truth: Chain) -> tuple[int, int, int]:
    a = {h.index for h in pred.hazards}
    b = {h.index for h in truth.hazards}
    return len(a & b), len(a - b), len(b - a)


def _speed_from_input(inp: str) -> float:
    for line in inp.splitlines():
        if line.startswith("Ego: speed "):
            return int(line.split()[2]) / 10.0
    return 0.0


def _mean(v: list[float]) -> float:
    return float(np.mean(v)) if v else float("nan")


__all__ = ["EvalReport", "evaluate", "constant_velocity_poses", "displacement_errors", "Proposal"]
