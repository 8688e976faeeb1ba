"""Fixtures of the LLM tests."""

from __future__ import annotations

import pytest

from tests.builders import synthetic_scenario


@pytest.fixture(scope="session")
def scenarios():
    return [synthetic_scenario(k, seed=s) for k in ("stop_red", "cruise", "lane_change") for s in (0, 1)]


@pytest.fixture(scope="session")
def samples(scenarios):
    from align2act.llm.data import candidate_frames
    from align2act.llm.labels import sample_from_scenario

    return [sample_from_scenario(sc, f) for sc in scenarios for f in candidate_frames(sc, 6)]


@pytest.fixture(scope="session")
def tokenizer(samples):
    from align2act.llm.tokenizer import train_tokenizer

    return train_tokenizer([s.prompt.text() + s.output for s in samples], vocab_size=400)


@pytest.fixture(scope="session", autouse=True)
def _one_torch_thread():
    # the machine is shared: several torch threads per test process oversubscribe the cores (measured 20x slower)
    try:
        import torch
    except ImportError:
        yield
        return
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)
