import pytest
import torch

from onetwovla.modules import OneTwoVLA, OneTwoVLAConfig


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)
    torch.manual_seed(0)


@pytest.fixture(
    params=[("packed", False), ("slots", False), ("packed", True)], ids=["packed", "slots", "state"]
)
def cfg(request) -> OneTwoVLAConfig:
    """The tiny model in both position layouts, and with the proprio state token in its prefix."""
    positions, state_token = request.param
    # untied head: a random tied head tends to repeat its input token, which makes decoding tests weak
    return OneTwoVLAConfig.tiny(
        tie_word_embeddings=False,
        max_objects=4,
        action_horizon=6,
        positions=positions,
        state_token=state_token,
    )


@pytest.fixture
def model(cfg) -> OneTwoVLA:
    torch.manual_seed(0)
    return OneTwoVLA(cfg).eval()
