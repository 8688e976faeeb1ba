import json

import pytest

from align2act.llm import default
from align2act.llm.prompt import PromptConfig


def test_prompt_config_saved_beside_a_model_round_trips(tmp_path):
    cfg = PromptConfig(max_agents=8, frame_mode="route", instruction_style="short")
    default.save_prompt_config(tmp_path, cfg)
    assert default.load_prompt_config(tmp_path) == cfg
    assert default.load_prompt_config(tmp_path / "elsewhere") == PromptConfig()


def test_prompt_config_with_unknown_field_is_refused(tmp_path):
    (tmp_path / default.PROMPT_CONFIG_FILE).write_text(json.dumps({"max_agent": 3}))
    with pytest.raises(ValueError, match="max_agent: unknown key"):
        default.load_prompt_config(tmp_path)


def test_resolve_model_names_what_is_wrong(tmp_path):
    with pytest.raises(ValueError, match="is not a model folder"):
        default.resolve_model(tmp_path / "nope")
    assert default.resolve_model(tmp_path) == tmp_path
