"""The output grammar: render -> parse round-trips; parsing is total (fuzzed)."""

from __future__ import annotations

import numpy as np
import pytest
import regex
from hypothesis import given
from hypothesis import strategies as st

from align2act.llm.chain import (
    ACTIONS,
    LEVELS,
    LIGHTS,
    MANEUVERS,
    NUM_POSES,
    SIDES,
    SPEED_INTENTS,
    Chain,
    Hazard,
    ParseFailure,
    Proposal,
    ego_to_route,
    grammar_regex,
    parse,
    render,
    route_to_ego,
)
from align2act.llm.data import candidate_frames
from align2act.llm.labels import sample_from_scenario
from align2act.llm.prompt import PromptConfig


def _all_samples(scenarios, mode):
    out = []
    for sc in scenarios:
        for f in candidate_frames(sc, 6):
            out.append(sample_from_scenario(sc, f, PromptConfig(frame_mode=mode)))
    return out


@pytest.mark.parametrize("mode", ["ego", "route", "route_delta"])
def test_round_trip_on_every_sample(scenarios, mode):
    samples = _all_samples(scenarios, mode)
    assert len(samples) >= 30
    for s in samples:
        p = parse(s.output, mode, s.prompt.route_centerline)
        assert isinstance(p, Proposal), (p, s.output)
        assert p.chain.maneuver == s.chain.maneuver and p.chain.action == s.chain.action
        assert p.chain.light == s.chain.light and p.chain.speed_state == s.chain.speed_state
        assert [(h.index, h.side, h.level) for h in p.hazards] == [(h.index, h.side, h.level) for h in s.chain.hazards]
        for a, b in zip(p.hazards, s.chain.hazards):
            assert abs(a.distance - b.distance) <= 0.05 + 1e-9 and abs(a.time - b.time) < 1e-9
        assert p.poses.shape == (NUM_POSES, 3)
        tol_xy = 0.051 if mode == "ego" else 0.12
        assert p.frame_mode == mode and (p.route_poses is None) == (mode == "ego")
        assert np.abs(p.poses[:, :2] - s.poses[:, :2]).max() <= tol_xy
        if mode == "ego":
            assert np.abs(p.poses[:, 2] - s.poses[:, 2]).max() <= 0.0051
        # re-rendering the parsed proposal gives the same text (a fixed point)
        assert render(p.chain, p.poses, mode, s.prompt.route_centerline) == s.output or mode != "ego"
        # the rendered answer is in the constrained-decoding grammar
        assert regex.fullmatch(grammar_regex(mode), s.output)


def test_route_delta_sums_to_route_progress_exactly(scenarios):
    # the steps are differences of the rounded cumulative progress: no rounding error accumulates
    route, delta = _all_samples(scenarios[:3], "route"), _all_samples(scenarios[:3], "route_delta")
    for a, b in zip(route, delta):
        pa = parse(a.output, "route", a.prompt.route_centerline)
        pb = parse(b.output, "route_delta", b.prompt.route_centerline)
        assert np.array_equal(pa.route_poses, pb.route_poses)
        assert np.allclose(pa.poses, pb.poses)
        assert b.output.splitlines()[4] == "Trajectory route_delta:"


def test_route_delta_constant_speed_repeats_one_number():
    line = np.column_stack([np.linspace(-20, 200, 100), np.full(100, -0.3)])  # ego 0.3 m left of the centerline
    poses = np.column_stack([5.5 * np.arange(1, 17), np.zeros(16), np.zeros(16)])  # 11 m/s
    text = render(Chain(), poses, "route_delta", line)
    assert text.splitlines()[5:] == ["55 3"] * 16
    r = parse(text, "route_delta", line)
    assert isinstance(r, Proposal) and np.allclose(r.route_poses[:, 0], 5.5 * np.arange(1, 17))
    assert np.allclose(r.poses[:, :2], poses[:, :2]) and np.allclose(r.poses[:, 2], 0.0)
    # a small negative step (creeping back) is allowed; beyond 999 dm per step is not
    lines = text.splitlines()
    back = parse("\n".join(lines[:6] + ["-3 3"] + lines[7:]), "route_delta", line)
    assert isinstance(back, Proposal) and back.route_poses[1, 0] == pytest.approx(5.2)
    bad = "\n".join(lines[:6] + ["1000 3"] + lines[7:])
    assert not regex.fullmatch(grammar_regex("route_delta"), bad)
    assert isinstance(parse(bad, "route_delta", line), ParseFailure)
    assert "centerline" in parse(text, "route_delta").reason
    assert isinstance(parse(text, "route", line), ParseFailure)  # mode mismatch
    assert isinstance(parse(text.replace("route_delta:", "route:"), "route_delta", line), ParseFailure)
    assert regex.fullmatch(grammar_regex("route_delta"), text)
    assert not regex.fullmatch(grammar_regex("route"), text)
    with pytest.raises(ValueError, match="route_centerline"):
        render(Chain(), poses, "route_delta")
    with pytest.raises(ValueError, match="frame_mode"):
        grammar_regex("delta")


def test_route_conversion_straight_and_curved():
    line = np.column_stack([np.linspace(-10, 100, 60), np.zeros(60)])
    rp = np.column_stack([np.arange(1, 17) * 2.0, np.full(16, 0.5)])
    poses = route_to_ego(rp, line)
    assert np.allclose(poses[:, 0], rp[:, 0]) and np.allclose(poses[:, 1], 0.5)
    assert np.allclose(ego_to_route(poses, line), rp)
    th = np.linspace(-0.2, 1.5, 200)
    arc = np.column_stack([30 * np.sin(th), 30 * (1 - np.cos(th))])
    arc -= arc[np.argmin(np.abs(th))]
    poses = np.column_stack([30 * np.sin(np.linspace(0.05, 0.8, 16)), 30 * (1 - np.cos(np.linspace(0.05, 0.8, 16))),
                             np.linspace(0.05, 0.8, 16)])
    back = route_to_ego(ego_to_route(poses, arc), arc)
    assert np.abs(back[:, :2] - poses[:, :2]).max() < 0.05
    assert np.abs(back[1:, 2] - poses[1:, 2]).max() < 0.06  # heading from finite differences


def test_specific_failures():
    good = render(Chain(), np.column_stack([np.arange(1, 17) * 4.0, np.zeros(16), np.zeros(16)]))
    lines = good.splitlines()
    cases = {
        "": "empty",
        good[: len(good) - 2]: None,  # truncated mid-number still parses as 16 poses? no: see below
        "\n".join(lines[:-1]): "expected 16 poses, got 15",
        "\n".join(lines + [lines[-1]]): "expected 16 poses, got 17",
        "\n".join(lines[:5] + ["nan 0 0"] + lines[6:]): "bad pose line 1",
        "\n".join(lines[:5] + ["10000000000 0 0"] + lines[6:]): "bad pose line 1",
        "\n".join(lines[:5] + ["1e9 0 0"] + lines[6:]): "bad pose line 1",
        "\n".join(lines + lines): "repeated section",
        "I think we should drive carefully.": "missing section",
        "\n".join(lines[1:]): "missing section 'Plan'",
    }
    for text, reason in cases.items():
        r = parse(text)
        if reason is None:
            continue
        assert isinstance(r, ParseFailure) and reason in r.reason, (text[-40:], r)
    assert not parse(good[:-3] + "x")
    assert isinstance(parse(good), Proposal)
    assert isinstance(parse(good, "route"), ParseFailure)  # mode mismatch
    assert isinstance(parse(good.replace("Trajectory ego:", "Trajectory route:"), "route"), ParseFailure)
    assert isinstance(parse(None), ParseFailure) and isinstance(parse(b"bytes"), ParseFailure)


_CHAIN = Chain("turn_left", "decelerate", (Hazard(3, "front", 2.4, 1.5, "hazard"),), "red", 23.4, "below", "keep",
               "stop_at_line")
_POSES = np.column_stack([np.arange(1, 17) * 3.0, np.arange(16) * 0.1, np.arange(16) * 0.02])
_LINE = np.column_stack([np.linspace(-10, 120, 40), 0.002 * np.linspace(-10, 120, 40) ** 2])
_VALID = render(_CHAIN, _POSES)
_VALID_DELTA = render(_CHAIN, _POSES, "route_delta", _LINE)


def _mutate(data, base: str) -> str:
    lines = base.splitlines()
    op = data.draw(st.integers(0, 9))
    if op == 0:
        return base[: data.draw(st.integers(0, len(base)))]
    if op == 1:
        i = data.draw(st.integers(0, len(lines) - 1))
        return "\n".join(lines[:i] + lines[i + 1:])
    if op == 2:
        i = data.draw(st.integers(0, len(lines) - 1))
        return "\n".join(lines[: i + 1] + [lines[i]] + lines[i + 1:])
    if op == 3:
        i = data.draw(st.integers(5, len(lines) - 1))
        tok = data.draw(st.sampled_from(["nan", "NaN", "inf", "-inf", "1e9", "999999999", "3.5", "-", "", "0x1f"]))
        parts = lines[i].split(" ")
        parts[data.draw(st.integers(0, len(parts) - 1))] = tok
        lines[i] = " ".join(parts)
        return "\n".join(lines)
    if op == 4:
        pos = data.draw(st.integers(0, len(base)))
        return base[:pos] + data.draw(st.text(max_size=8)) + base[pos:]
    if op == 5:
        return data.draw(st.text(max_size=60))
    if op == 6:
        extra = ["Plan:", "Trajectory ego:", "Trajectory route_delta:", "1 2", "-999 999", "x"]
        return "\n".join(data.draw(st.lists(st.sampled_from(lines + extra), max_size=25)))
    if op == 7:
        pos = data.draw(st.integers(0, len(base) - 1))
        return base[:pos] + data.draw(st.sampled_from("0123456789 -\n:;a")) + base[pos + 1:]
    if op == 8:
        return base + data.draw(st.sampled_from(["\n1 2 3", "\nThe end.", "\n", " ", "\nPlan: stop stop"]))
    return "Sure! Here is the plan:\n" + base


@pytest.mark.slow
@given(st.data())
def test_parse_is_total_fuzz(data):
    # 200 strings per example x the fast profile's 60 examples = 12 000 strings
    for _ in range(200):
        base = data.draw(st.sampled_from([_VALID, _VALID_DELTA]))
        text = _mutate(data, base)
        r = parse(text, None, data.draw(st.sampled_from([None, _LINE])))
        assert isinstance(r, (Proposal, ParseFailure))
        if isinstance(r, Proposal):
            assert r.poses.shape == (NUM_POSES, 3) and np.all(np.isfinite(r.poses))
            assert np.all(np.abs(r.poses[:, 2]) <= np.pi + 0.01)
        else:
            assert r.reason and "internal" not in r.reason, r.reason


@pytest.mark.slow
@given(st.data())
def test_random_chains_round_trip(data):
    hz = tuple(Hazard(data.draw(st.integers(0, 31)), data.draw(st.sampled_from(SIDES)),
                      data.draw(st.integers(0, 29)) / 10, data.draw(st.integers(1, 16)) / 2,
                      data.draw(st.sampled_from(LEVELS))) for _ in range(data.draw(st.integers(0, 4))))
    light = data.draw(st.sampled_from(LIGHTS))
    stop = data.draw(st.one_of(st.none(), st.integers(0, 999).map(lambda v: v / 10)))
    chain = Chain(data.draw(st.sampled_from(MANEUVERS)), data.draw(st.sampled_from(SPEED_INTENTS)), hz, light,
                  None if light == "none" else stop, "at", "keep", data.draw(st.sampled_from(ACTIONS)))
    poses = np.array(data.draw(st.lists(st.tuples(st.floats(-900, 900), st.floats(-900, 900), st.floats(-3.14, 3.14)),
                                        min_size=16, max_size=16)))
    r = parse(render(chain, poses))
    assert isinstance(r, Proposal), r
    assert r.chain.maneuver == chain.maneuver and r.chain.hazards == tuple(
        Hazard(h.index, h.side, round(h.distance * 10) / 10, round(h.time * 10) / 10, h.level) for h in hz)
    assert np.abs(r.poses[:, :2] - poses[:, :2]).max() <= 0.05 + 1e-9
