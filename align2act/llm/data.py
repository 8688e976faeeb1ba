"""Training data: Alpaca-style records (`instruction`, `input`, `output`) from logged scenarios.

Several frames per scenario, stratified by scenario type (round-robin over types), filtered by token
length (with a real tokenizer), written as JSONL (loadable with `datasets.load_dataset("json", ...)`) with
a dataset card (counts per type, token-length histogram) beside it.
"""

from __future__ import annotations

import json
import random
from collections import defaultdict
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..atomic import write_atomic
from ..scenario import Scenario
from .chain import NUM_POSES, POSE_DT
from .labels import LabelConfig, Sample, sample_from_scenario
from .prompt import PromptConfig, format_alpaca


@dataclass(frozen=True)
class DataConfig:
    frames_per_scenario: int = 4
    min_frame_gap_s: float = 1.0
    max_tokens: int = 2048  # prompt + answer, with the measuring tokenizer
    seed: int = 0

    def __post_init__(self) -> None:
        if self.frames_per_scenario < 1:
            raise ValueError(f"data.frames_per_scenario: must be >= 1, got {self.frames_per_scenario!r}")


def candidate_frames(scenario: Scenario, k: int, min_gap_s: float = 1.0) -> list[int]:
    """Up to `k` frames spread evenly over the simulated part that still have 8 s of logged future."""
    last = min(scenario.end_index, scenario.num_frames - 1 - int(round(NUM_POSES * POSE_DT / scenario.dt)))
    first = scenario.start_index
    if last < first:
        return []
    frames = np.unique(np.linspace(first, last, k).round().astype(int))
    gap = max(1, int(round(min_gap_s / scenario.dt)))
    out: list[int] = []
    for f in frames:
        if not out or f - out[-1] >= gap:
            out.append(int(f))
    return out


def build_samples(scenarios: Iterable[Scenario], n: int, token_length: Callable[[str], int],
                  prompt_config: PromptConfig = PromptConfig(), label_config: LabelConfig = LabelConfig(),
                  config: DataConfig = DataConfig(), progress: bool = False) -> tuple[list[Sample], dict]:
    """At most `n` samples, stratified by scenario type; returns (samples, card)."""
    if n < 1:
        raise ValueError(f"n: must be >= 1, got {n!r}")
    buckets: dict[str, list[tuple[Sample, int]]] = defaultdict(list)
    dropped_long = dropped_future = 0
    seen = 0
    it = scenarios
    if progress:
        from tqdm import tqdm
        it = tqdm(scenarios, desc="scenarios", unit="scn")
    for sc in it:
        seen += 1
        for f in candidate_frames(sc, config.frames_per_scenario, config.min_frame_gap_s):
            s = sample_from_scenario(sc, f, prompt_config, label_config)
            if s is None:
                dropped_future += 1
                continue
            length = token_length(format_alpaca(s.prompt.instruction, s.prompt.input, s.output))
            if length > config.max_tokens:
                dropped_long += 1
                continue
            buckets[s.scenario_type].append((s, length))
        # enough candidates in every type seen so far: stop reading (scenario sources can be long)
        if sum(len(b) for b in buckets.values()) >= 3 * n and seen >= 3 * len(buckets):
            break
    rng = random.Random(config.seed)
    for b in buckets.values():
        rng.shuffle(b)
    chosen: list[tuple[Sample, int]] = []
    types = sorted(buckets)
    i = 0
    while len(chosen) < n and any(buckets[t] for t in types):
        t = types[i % len(types)]
        if buckets[t]:
            chosen.append(buckets[t].pop())
        i += 1
    samples = [s for s, _ in chosen]
    lengths = np.array([length for _, length in chosen], dtype=np.int64)
    answers = np.array([token_length(s.output) for s in samples], dtype=np.int64)
    card = dataset_card(samples, lengths, prompt_config, config, dropped_long, dropped_future, seen, answers)
    return samples, card


def dataset_card(samples: list[Sample], lengths: np.ndarray, prompt_config: PromptConfig, config: DataConfig,
                 dropped_long: int, dropped_future: int, scenarios_read: int,
                 answer_lengths: np.ndarray | None = None) -> dict:
    """Counts per type, the token-length histogram (prompt + answer) and, given `answer_lengths` (tokens of each
    answer alone), the prompt and answer token statistics."""
    counts: dict[str, int] = defaultdict(int)
    for s in samples:
        counts[s.scenario_type] += 1
    edges = [0, 256, 512, 768, 1024, 1280, 1536, 2048, 4096, 1 << 20]
    hist = np.histogram(lengths, bins=edges)[0].tolist() if len(lengths) else [0] * (len(edges) - 1)
    return {
        "samples": len(samples), "scenarios_read": scenarios_read, "per_type": dict(sorted(counts.items())),
        "token_length": {"edges": edges, "counts": hist,
                         "mean": float(lengths.mean()) if len(lengths) else 0.0,
                         "max": int(lengths.max()) if len(lengths) else 0},
        **({} if answer_lengths is None or not len(lengths) else {
            "prompt_tokens": {"mean": float((lengths - answer_lengths).mean()),
                              "max": int((lengths - answer_lengths).max())},
            "answer_tokens": {"mean": float(answer_lengths.mean()), "max": int(answer_lengths.max())}}),
        "dropped_too_long": dropped_long, "dropped_no_future": dropped_future,
        "prompt_config": asdict(prompt_config), "data_config": asdict(config),
    }


def write_dataset(samples: list[Sample], card: dict, out: str | Path) -> tuple[Path, Path]:
    """`out` (.jsonl) and its card (`<out>.card.md` + `<out>.card.json`)."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(out, "".join(json.dumps(s.record()) + "\n" for s in samples))
    card_json = out.with_suffix(".card.json")
    write_atomic(card_json, json.dumps(card, indent=2))
    lines = [f"# Dataset card: {out.name}", "", f"{card['samples']} samples from {card['scenarios_read']} scenarios "
             f"(dropped: {card['dropped_too_long']} too long, {card['dropped_no_future']} without 8 s of future).",
             "", "| scenario type | samples |", "|---|---|"]
    lines += [f"| {t} | {c} |" for t, c in card["per_type"].items()]
    tl = card["token_length"]
    lines += ["", f"Token length (prompt + answer): mean {tl['mean']:.0f}, max {tl['max']}."]
    if "answer_tokens" in card:
        pt, at = card["prompt_tokens"], card["answer_tokens"]
        lines += [f"Prompt (template + instruction + input): mean {pt['mean']:.0f}, max {pt['max']}; "
                  f"answer ({'chain + ' if card.get('prompt_config', {}).get('chain', True) else ''}trajectory): "
                  f"mean {at['mean']:.0f}, max {at['max']} tokens."]
    lines += ["",
              "| tokens | samples |", "|---|---|"]
    lines += [f"| {a}-{b} | {c} |" for a, b, c in zip(tl["edges"][:-1], tl["edges"][1:], tl["counts"]) if c]
    card_md = out.with_suffix(".card.md")
    write_atomic(card_md, "\n".join(lines) + "\n")
    return card_json, card_md


def read_dataset(path: str | Path) -> list[dict]:
    path = Path(path)
    if not path.exists():
        raise ValueError(f"data: {str(path)!r} does not exist")
    out = []
    for i, line in enumerate(path.read_text().splitlines()):
        if not line.strip():
            continue
        rec = json.loads(line)
        for key in ("instruction", "input", "output"):
            if not isinstance(rec.get(key), str):
                raise ValueError(f"data {path.name} line {i + 1}: field {key!r} missing or not text")
        out.append(rec)
    return out


def scenarios_from_paths(paths: Iterable[str | Path]) -> Iterable[Scenario]:
    """Scenarios from files, loaded lazily: `.a2a.npz` (ours), ScenarioNet `.pkl` (imported on the fly, the
    logged ego as the expert), or folders holding either (searched recursively, sorted). Anything else is an
    error naming the path."""
    from ..importers import load_scenarionet
    from ..scenario_io import load_scenario

    for raw in paths:
        path = Path(raw)
        if path.is_dir():
            files = sorted(p for p in path.rglob("*") if p.name.endswith((".a2a.npz", ".pkl")))
            if not files:
                raise ValueError(f"include: {path} holds no .a2a.npz or .pkl files")
            yield from scenarios_from_paths(files)
        elif not path.exists():
            raise FileNotFoundError(f"include: {path} does not exist")
        elif path.name.endswith(".npz"):
            yield load_scenario(path)
        elif path.suffix == ".pkl":
            yield load_scenarionet(path)
        else:
            raise ValueError(f"include: {path}: expected a .a2a.npz, a ScenarioNet .pkl or a folder of them")


def scenarios_from_split(split: str, limit: int | None = None, seed: int = 0,
                         train_size: int | None = None) -> Iterable[Scenario]:
    """Scenarios of a registry split (shuffled with `seed`), loaded lazily one by one. `train_size`:
    how many scenarios an open-ended split (`builtin-train`, `builtin-longtail-train`) should hold (its
    default otherwise)."""
    from ..scenarios.registry import get_scenario, list_scenarios

    open_ended = split in ("builtin-train", "builtin-longtail-train")
    ids = list(list_scenarios(split, n=train_size) if open_ended else list_scenarios(split))
    if not ids:
        raise ValueError(f"split: {split!r} has no scenarios")
    random.Random(seed).shuffle(ids)
    for sid in ids[:limit]:
        yield get_scenario(sid)


def scenarios_from_splits(splits: Sequence[str], seed: int = 0, train_size: int | None = None) -> Iterable[Scenario]:
    """Several splits, one scenario of each in turn (each shuffled with `seed`): a reader that stops once it has
    enough candidates per type (build_samples) has then seen the types of every split, e.g. `builtin-train`
    mixed with `builtin-longtail-train`."""
    if not splits:
        raise ValueError("split: give at least one split")
    sources = [iter(scenarios_from_split(s, seed=seed, train_size=train_size)) for s in splits]
    while sources:
        for src in list(sources):
            try:
                yield next(src)
            except StopIteration:
                sources.remove(src)
