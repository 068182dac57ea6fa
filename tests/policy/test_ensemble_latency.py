import math

import pytest
import torch

from onetwovla.policy import LatencyModel, ensemble


def test_temporal_ensemble_matches_hand_computed_example():
    """H = 3, a chunk every step for two steps, k = ln 2 so the weights are 1 (oldest) and 1/2."""
    k = math.log(2.0)
    chunks = torch.zeros(1, 3, 3, 1)
    age = torch.full((1, 3), -1)
    on = torch.tensor([True])
    a = torch.tensor([[[1.0], [2.0], [3.0]]])
    b = torch.tensor([[[10.0], [20.0], [30.0]]])
    out = []
    ensemble.push(chunks, age, a, on)
    out.append(ensemble.current(chunks, age, k)[0].item())  # t=0: a0
    ensemble.advance(age)
    ensemble.push(chunks, age, b, on)
    for _ in range(3):
        out.append(ensemble.current(chunks, age, k)[0].item())
        ensemble.advance(age)
    action, covered = ensemble.current(chunks, age, k)
    # t=1: (1*2 + 0.5*10)/1.5; t=2: (1*3 + 0.5*20)/1.5; t=3: a expired, b2 = 30
    assert out == pytest.approx([1.0, 7 / 1.5, 13 / 1.5, 30.0])
    assert not covered.item()  # t=4: nothing left


def test_ensemble_k_zero_is_mean_and_negative_k_favours_newest():
    chunks = torch.zeros(1, 2, 4, 1)
    age = torch.full((1, 2), -1)
    on = torch.tensor([True])
    ensemble.push(chunks, age, torch.full((1, 4, 1), 0.0), on)
    ensemble.advance(age)
    ensemble.advance(age)
    ensemble.push(chunks, age, torch.full((1, 4, 1), 6.0), on)
    assert ensemble.current(chunks, age, 0.0)[0].item() == pytest.approx(3.0)
    assert ensemble.current(chunks, age, -math.log(2.0))[0].item() == pytest.approx((0 + 2 * 6) / 3)
    assert ensemble.slots_needed(8, 4) == 2 and ensemble.slots_needed(8, 3) == 3


def test_ensemble_is_per_env():
    chunks = torch.zeros(2, 2, 2, 1)
    age = torch.full((2, 2), -1)
    ensemble.push(chunks, age, torch.tensor([[[1.0], [2.0]], [[5.0], [6.0]]]), torch.tensor([True, False]))
    act, covered = ensemble.current(chunks, age, 0.01)
    assert covered.tolist() == [True, False] and act[0].item() == 1.0


def test_latency_model_paper_fit_and_json(tmp_path):
    lat = LatencyModel.paper()
    for n, s in [(20, 0.853), (100, 2.346), (200, 4.361)]:
        assert lat.reasoning(n) == pytest.approx(s, rel=0.05)
    fit = LatencyModel.fit([(10, 0.2), (30, 0.4)], act_s=0.01)
    assert fit.reasoning(20) == pytest.approx(0.3) and fit.reason_per_token_s == pytest.approx(0.01)
    fit.to_json(tmp_path / "lat.json")
    assert LatencyModel.from_json(tmp_path / "lat.json") == fit
    with pytest.raises(ValueError, match="two"):
        LatencyModel.fit([(10, 0.2)], act_s=0.01)


def test_agree_says_whether_every_covering_chunk_is_on_one_side_of_the_split():
    """Three envs, two slots, H = 4: both proposals closed; one open and one closed; one slot empty."""
    chunks = torch.zeros(3, 2, 4, 2)
    chunks[1, 0, :, 1] = 0.08  # env 1: the newest chunk opens, the older one stays closed
    chunks[2, 0, :, 1] = 0.08  # env 2: the same, but its older slot is empty
    chunks[:, :, :, 0] = 0.5  # the other column never matters
    age = torch.tensor([[0, 2], [1, 3], [1, -1]])
    assert ensemble.agree(chunks, age, 0.04).tolist() == [True, False, True]
    # the proposal for this step is read at each chunk's age: env 1's older chunk opens at its step 3
    chunks[1, 1, 3, 1] = 0.08
    assert ensemble.agree(chunks, age, 0.04).tolist() == [True, True, True]
    assert ensemble.agree(chunks, torch.full((3, 2), -1), 0.04).all()  # nothing covers the step
