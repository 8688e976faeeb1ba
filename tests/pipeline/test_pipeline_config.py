"""The pipeline config: stages nested (llm with prompt and generation, shield, mpc), wrong types and ranges
refused at load with file, key and value named (issue 15 item 3), and the CLI's one-line error."""

import dataclasses

import pytest

import mpc
import shield
from align2act.cli import main
from align2act.core.config import ConfigError
from align2act.pipeline import Align2ActPlanner, RulesPlanner, load_pipeline_config
from align2act.pipeline.config import PipelineConfig

BAD = [  # (YAML, the key path the error names, the value it shows)
    ('llm:\n  enabled: "no"\n', "llm.enabled", "'no'"),  # the string "no" turned the LLM on
    ('shield: "false"\n', "shield", "'false'"),  # and "false" left the shield on
    ("shield:\n  enabled: 'false'\n", "shield.enabled", "'false'"),
    ("mpc:\n  dt: 0\n", "mpc.dt", "0.0"),
    ("mpc:\n  horizon_s: -8\n", "mpc.horizon_s", "-8.0"),
    ("shield:\n  proposals:\n    dt: 0\n", "shield.proposals.dt", "0.0"),
    ("shield:\n  proposals:\n    horizon: -8\n", "shield.proposals.horizon", "-8.0"),
    ("shield:\n  proposals:\n    lateral_offsets: []\n", "shield.proposals.lateral_offsets", "()"),
    ("shield:\n  drivable_tolerance: .inf\n", "shield.drivable_tolerance", "inf"),
    ('mpc_error_blend_curvature: "abc"\n', "mpc_error_blend_curvature", "'abc'"),
    ("llm:\n  replan_every: 2.5\n", "llm.replan_every", "2.5"),
    ("llm:\n  generation:\n    top_p: 0\n", "llm.generation.top_p", "0.0"),
    ("llm:\n  prompt:\n    frame_mode: xy\n", "llm.prompt.frame_mode", "'xy'"),
    ("llm:\n  temperature: 0.3\n", "llm.temperature", "llm.generation.temperature"),  # moved: says where to
    ("mpc:\n  backend: cvxpy\n", "mpc.backend", "'cvxpy'"),
    ("shield:\n  critical_distance: 5.0\n", "shield.critical_distance", "5.0"),  # a cross-field check
]


@pytest.mark.parametrize("text, key, shown", BAD, ids=[b[1] for b in BAD])
def test_wrong_types_and_ranges_are_refused_naming_file_key_and_value(tmp_path, text, key, shown):
    f = tmp_path / "bad.yaml"
    f.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_pipeline_config(f)
    message = str(info.value)
    assert message.startswith(f"{f}: {key}: ") and shown in message and "\n" not in message, message


def test_named_ablations_switch_stages_and_keep_the_defaults():
    default = PipelineConfig()
    assert load_pipeline_config("default") == default
    assert load_pipeline_config("no_llm") == dataclasses.replace(
        default, llm=dataclasses.replace(default.llm, enabled=False))
    only = load_pipeline_config("llm_only")
    assert not only.shield.enabled and not only.mpc.enabled and only.llm.enabled
    assert not load_pipeline_config("no_mpc").mpc.enabled
    # the stage configs are the shield's and the MPC's own, with their defaults
    assert isinstance(default.shield, shield.ShieldConfig) and isinstance(default.mpc, mpc.MPCConfig)
    assert dataclasses.asdict(default.shield) == {**dataclasses.asdict(shield.ShieldConfig()), "enabled": True}
    # ... except the knot grid: the pipeline smooths on the plan's 16 knots at 0.5 s (DESIGN §10)
    assert dataclasses.asdict(default.mpc) == {**dataclasses.asdict(mpc.MPCConfig()), "enabled": True, "dt": 0.5}


def test_a_stage_may_name_a_file_or_a_named_config(tmp_path):
    (tmp_path / "strict.yaml").write_text("drivable_tolerance: 0.1\nproposals:\n  lateral_offsets: [0.0]\n")
    (tmp_path / "pipe.yaml").write_text("shield: strict.yaml\nmpc: casadi\n")  # relative to the pipeline file
    c = load_pipeline_config(tmp_path / "pipe.yaml")
    assert c.shield.drivable_tolerance == 0.1 and c.shield.proposals.lateral_offsets == (0.0,)
    assert c.shield.enabled and c.mpc.backend == "fatrop" and c.mpc.dt == 0.5
    (tmp_path / "strict.yaml").write_text("proposals:\n  lateral_offsets: []\n")
    with pytest.raises(ConfigError, match=r"strict.yaml: proposals.lateral_offsets: must not be empty"):
        load_pipeline_config(tmp_path / "pipe.yaml")


def test_prompt_keys_overlay_the_prompt_the_model_was_trained_with(tmp_path):
    from align2act.core.config import overlay
    from align2act.llm.default import EMBEDDED_DIR, load_prompt_config

    c = load_pipeline_config({"llm": {"prompt": {"max_agents": 4}}})
    assert c.llm.prompt == {"max_agents": 4}
    trained = load_prompt_config(EMBEDDED_DIR)
    prompt = overlay(trained, c.llm.prompt)
    assert prompt.max_agents == 4 and prompt.instruction_style == trained.instruction_style == "short"


def test_the_planners_use_the_nested_configs():
    p = Align2ActPlanner({"llm": {"enabled": False}, "shield": {"enabled": False}, "mpc": {"backend": "ipopt"}},
                         proposer=object())
    assert p.shield is None and p.smoother.cfg.backend == "ipopt"
    tight = Align2ActPlanner({"shield": shield.ShieldConfig(drivable_tolerance=0.2)}, proposer=object())
    assert tight.shield.cfg.drivable_tolerance == 0.2 and tight.config.shield.enabled  # a plain ShieldConfig
    assert RulesPlanner({"proposals": {"speed_fractions": [0.3]}}).config.proposals.speed_fractions == (0.3,)
    with pytest.raises(ConfigError, match="proposals.speed_fractions"):
        RulesPlanner({"proposals": {"speed_fractions": "fast"}})


def test_cli_turns_a_config_error_into_one_line_and_exit_2(tmp_path, capsys):
    f = tmp_path / "bad.yaml"
    f.write_text('llm:\n  enabled: "no"\n')
    assert main(["demo", "--config", str(f), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"align2act: error: {f}: llm.enabled: must be true or false, got 'no'"
    assert main(["demo", "--config", "no_such_config", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert "no_such_config" in err and "no_llm" in err and len(err.splitlines()) == 1
    t = tmp_path / "train.yaml"
    t.write_text("lora: true\n")
    assert main(["train", "--config", str(t)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"align2act: error: {t}: lora: must be a mapping of LoraSettings keys or null")
    assert main(["train", "--config", "paper_llama2_7b", "--set", "lora.rank=0"]) == 2  # nested --set keys
    assert capsys.readouterr().err.strip() == "align2act: error: lora.rank: must be at least 1, got 0"
    assert not (tmp_path / "out").exists()
