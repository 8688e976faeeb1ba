"""The prompt's stated facts (PromptConfig.facts): the ego's step, the lead on the route, the agents near the
nominal drive. Off by default, so a model trained without them is prompted as it was trained."""

import re

import numpy as np
import pytest

from align2act.llm.chain import HAZARDS_RE
from align2act.llm.prompt import PromptConfig, build_prompt, instruction_text
from tests.builders import (
    START,
    constant_track,
    ego_log_from_speeds,
    make_scenario,
    straight_lane,
)

FACTS = PromptConfig(max_agents=8, instruction_style="short", facts=True)


def _scene(ego_speed, agents):
    """A straight lane along x (route), the ego at x = 0 at the start frame; agents: (x, y, vx, size)."""
    t = START + 200
    ego = ego_log_from_speeds(-ego_speed * START * 0.1, np.full(t, ego_speed))
    tracks = [{"states": constant_track(x - vx * START * 0.1, vx, t, y=y), "size": size} for x, y, vx, size in agents]
    sc = make_scenario([straight_lane(1, -100.0, 600.0)], ego, (1,), agents=tracks)
    return sc.scene_at(START, max_agents=8)


def _line(text, head):
    found = [ln for ln in text.splitlines() if ln.startswith(head)]
    assert len(found) == 1, (head, text)
    return found[0]


def test_facts_are_off_by_default_and_the_prompt_is_unchanged():
    scene = _scene(8.0, [(30.0, 0.0, 5.0, (4.6, 1.9))])
    plain = build_prompt(scene, PromptConfig(max_agents=8, instruction_style="short"))
    assert not re.search(r"^(Lead|Near):", plain.input, re.MULTILINE)
    assert " step " not in _line(plain.input, "Ego:")
    assert "Lead" not in plain.instruction
    facts = build_prompt(scene, FACTS)
    # the facts only add: every line of the plain prompt is there, in order
    extra = [ln for ln in facts.input.splitlines() if ln not in plain.input.splitlines()]
    assert [ln.split(":")[0] for ln in extra] == ["Ego", "Lead", "Near"]
    assert "Lead:" in facts.instruction and "Near:" in instruction_text(PromptConfig(facts=True))


@pytest.mark.parametrize("speed", [0.0, 7.38, 12.26])
def test_step_is_the_progress_in_half_a_second_in_decimetres(speed):
    ego = _line(build_prompt(_scene(speed, []), FACTS).input, "Ego:")
    assert ego.endswith(f" step {int(round(speed * 0.5 * 10))}")


def test_lead_is_the_nearest_agent_in_the_path_with_its_bumper_gap_and_speed():
    vehicle_front = 5.176 - 1.127  # the Pacifica: rear axle to front bumper
    agents = [(18.0, 3.5, 9.0, (4.6, 1.9)),   # nearer, but in the next lane: not in the path
              (40.0, 0.4, 6.0, (4.0, 1.8)),   # in the path
              (70.0, 0.0, 6.0, (4.6, 1.9)),   # in the path, farther
              (-15.0, 0.0, 9.0, (4.6, 1.9))]  # behind
    p = build_prompt(_scene(8.0, agents), FACTS)
    k = list(p.agent_ids).index(2)  # the second agent's prompt index (listed nearest first)
    gap = 40.0 - vehicle_front - 4.0 / 2
    assert _line(p.input, "Lead:") == f"Lead: a{k} gap {int(round(gap * 10))} speed 60"


def test_lead_is_none_without_an_agent_in_the_path():
    p = build_prompt(_scene(8.0, [(20.0, 3.5, 8.0, (4.6, 1.9)), (-10.0, 0.0, 8.0, (4.6, 1.9))]), FACTS)
    assert _line(p.input, "Lead:") == "Lead: none"
    assert _line(build_prompt(_scene(8.0, []), FACTS).input, "Lead:") == "Lead: none"


def test_near_names_the_agents_within_3_m_of_the_drive_along_the_route_as_hazards_does():
    # standing cars beside the lane: 1.0 m and 2.5 m of clearance to the ego's side pass within 3 m; 4 m does not
    half = 2.297 / 2 + 1.9 / 2
    agents = [(30.0, -(half + 1.0), 0.0, (4.6, 1.9)), (50.0, half + 2.5, 0.0, (4.6, 1.9)),
              (60.0, -(half + 4.0), 0.0, (4.6, 1.9))]
    p = build_prompt(_scene(10.0, agents), FACTS)
    near = _line(p.input, "Near:")
    assert re.fullmatch(HAZARDS_RE.replace("Hazards", "Near"), near)  # a Hazards step could copy it as it is
    idx = {int(i): k for k, i in enumerate(p.agent_ids)}
    parts = near[len("Near: "):].split("; ")
    assert [q.split()[0] for q in parts] == [f"a{idx[1]}", f"a{idx[2]}"]  # nearest first, the 4 m one left out
    # the side is where the agent is seen from the ego when they are closest: ahead as the ego's front comes
    # level with it (the first such time), else beside
    assert parts[0].split()[1] in ("front", "right") and parts[1].split()[1] in ("front", "left")
    assert parts[0].split()[2] == "10" and parts[0].endswith(" critical")  # 1.0 m: under 1.5 m
    assert parts[1].split()[2] == "25" and parts[1].endswith(" hazard")
    # at 10 m/s the ego's front reaches the first car's rear (30 - 2.3 - 4.05 m ahead) within 2.5 s
    assert 20 <= int(parts[0].split()[3]) <= 30


def test_a_standing_ego_still_finds_what_stands_in_its_way():
    # the nominal drive moves at 3 m/s at least: a car 10 m ahead in the lane is near it although the ego stands
    p = build_prompt(_scene(0.0, [(12.0, 0.0, 0.0, (4.6, 1.9))]), FACTS)
    near = _line(p.input, "Near:")
    assert near.startswith("Near: a0 front 0 ") and near.endswith("collision")


def test_a_dataset_built_with_facts_gives_its_model_the_prompt_with_facts(scenarios, tmp_path):
    # data build --facts -> the dataset card -> the trained model's prompt_config.json -> the planner's prompt
    from align2act.llm.data import DataConfig, build_samples, write_dataset
    from align2act.llm.default import load_prompt_config
    from align2act.llm.train import _save_data_prompt_config

    cfg = PromptConfig(max_agents=8, instruction_style="short", facts=True)
    samples, card = build_samples(scenarios[:2], 4, len, cfg, config=DataConfig(2))
    assert samples and all(_line(s.prompt.input, "Lead:") for s in samples)
    data = tmp_path / "d.jsonl"
    write_dataset(samples, card, data)
    model_dir = tmp_path / "model"
    model_dir.mkdir()
    _save_data_prompt_config(data, model_dir)
    assert load_prompt_config(model_dir) == cfg
