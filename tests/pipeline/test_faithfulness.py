"""`llm evaluate`'s check of the chain against the scene (align2act.pipeline.faithfulness.SceneChecker).

The model is replaced by an answer table (prompt -> text), so that what is scored is known: the labels
themselves (derived from the scene: every stated fact is confirmed), and the labels with the light flipped
(every flipped claim is refuted and shows in the light confusion table)."""

from dataclasses import dataclass

import pytest

from align2act.llm.default import load_prompt_config, resolve_model
from align2act.llm.evaluate import confusion_table, evaluate
from align2act.llm.labels import sample_from_scenario
from align2act.pipeline.faithfulness import SceneChecker
from align2act.scenarios.registry import get_scenario

IDS = ["builtin/starting_straight_traffic_light_intersection_traversal/0", "builtin/following_lane_with_lead/1",
       "builtin/starting_left_turn/2", "builtin/waiting_for_pedestrian_to_cross/0", "builtin/changing_lane/0"]


@dataclass
class _Result:
    text: str
    seconds: float = 0.01
    new_tokens: int = 1


class _Answers:
    """A generator that answers each prompt from a table (the evaluation's model interface)."""

    def __init__(self, answers: dict):
        self.answers = answers

    def generate(self, instruction, inp, config=None):
        return _Result(self.answers[(instruction, inp)])


@pytest.fixture(scope="module")
def data():
    pc = load_prompt_config(resolve_model("embedded"))
    scenarios = {}
    samples = []
    for sid in IDS:
        sc = get_scenario(sid)
        scenarios[sc.token] = sc
        for frame in (sc.start_index, sc.start_index + 30, sc.start_index + 60):
            s = sample_from_scenario(sc, frame, pc)
            if s is not None:
                samples.append(s)
    return pc, scenarios, samples


def test_the_labels_are_confirmed_by_their_scenes(data):
    pc, scenarios, samples = data
    gen = _Answers({(s.prompt.instruction, s.prompt.input): s.output for s in samples})
    rep = evaluate(gen, samples, pc.frame_mode, check=SceneChecker(scenarios, pc))
    assert rep.parse_failures == 0 and rep.samples == len(samples) >= 12
    assert rep.scene_claims["light"] == len(samples)
    for field in ("light", "stop_line", "speed_state"):
        assert rep.scene_accuracy[field] == 1.0, (field, rep.scene_accuracy)
    assert all(c == a for c, a in rep.confusion["light"])          # only the diagonal
    # the maneuver label follows the expert's next 8 s, the scene check the route's next turn within the
    # prompt's lookahead: before the turn lane the label says follow_lane where the route says turn_left
    # (stop / start are plans of their own, in the table but no claim about the route)
    off = {k: n for k, n in rep.confusion["maneuver"].items() if k[0] != k[1] and k[0] not in ("stop", "start")}
    assert set(off) <= {("follow_lane", "turn_left"), ("follow_lane", "turn_right")}
    assert rep.scene_accuracy["maneuver"] == 1.0 - sum(off.values()) / rep.scene_claims["maneuver"]
    assert {a for _, a in rep.confusion["light"]} >= {"red", "none"}
    # the labels' hazards (on the expert's path) are hazards of the shield's check (nominal or own path)
    assert rep.scene_hazard_precision == 1.0
    assert 0.0 < rep.scene_hazard_recall <= 1.0
    text = "\n".join(rep.lines())
    assert "against the scene: light 1.00" in text and "light (rows: scene, columns: claimed)" in text


def test_a_false_light_is_refuted_and_counted_in_the_confusion_table(data):
    pc, scenarios, samples = data
    flip = {"red": "green", "green": "red", "yellow": "green", "none": "none"}
    answers = {}
    n_flipped = 0
    for s in samples:
        light = s.chain.light
        if light != flip.get(light, light):
            n_flipped += 1
        answers[(s.prompt.instruction, s.prompt.input)] = s.output.replace(f"light {light}", f"light {flip[light]}")
    assert n_flipped >= 3
    rep = evaluate(_Answers(answers), samples, pc.frame_mode, check=SceneChecker(scenarios, pc))
    assert rep.parse_failures == 0
    assert rep.scene_claims["light"] - round(rep.scene_accuracy["light"] * rep.scene_claims["light"]) == n_flipped
    assert rep.confusion["light"].get(("green", "red"), 0) >= 1
    assert rep.scene_accuracy["stop_line"] == rep.scene_accuracy["speed_state"] == 1.0   # the others untouched


def test_confusion_table_rows_are_scene_values_and_columns_claims():
    rows = confusion_table("light", {("red", "green"): 2, ("green", "green"): 5, ("red", "red"): 1})
    assert rows[1] == "| scene | green | red |"
    assert rows[3] == "| green | 5 | 2 |" and rows[4] == "| red | 0 | 1 |"


def test_a_sample_of_an_unknown_scenario_is_named_in_the_error(data):
    pc, scenarios, samples = data
    with pytest.raises(KeyError, match="was not given"):
        SceneChecker({}, pc)(samples[0], None)
