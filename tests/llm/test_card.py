import json

from align2act.llm.card import _count_params, write_model_card


def test_model_card_with_loss_curve(tmp_path):
    cfg = {"hidden_size": 64, "intermediate_size": 128, "num_hidden_layers": 2, "num_attention_heads": 4,
           "num_key_value_heads": 2, "vocab_size": 100, "tie_word_embeddings": True}
    (tmp_path / "config.json").write_text(json.dumps(cfg))
    # attention 2*64*64 + 2*64*32, MLP 3*64*128, 2 norms per layer; tied embeddings; final norm
    assert _count_params(cfg) == 2 * (8192 + 4096 + 24576 + 128) + 6400 + 64
    path = write_model_card(tmp_path, {"batch_size": 8, "lr": 1e-3}, [5.0 / (1 + i) for i in range(50)],
                            {"samples": 10, "per_type": {"changing_lane": 10},
                             "prompt_config": {"frame_mode": "route"}},
                            {"samples": 4, "ade": 1.5, "fde": 3.0, "cv_ade": 2.0, "cv_fde": 5.0, "parse_failures": 0})
    text = path.read_text()
    assert "| this model | 1.50 | 3.00 |" in text and "| constant velocity | 2.00 | 5.00 |" in text
    assert (tmp_path / "loss_curve.png").stat().st_size > 1000
