"""Loss masking for every supervision pattern of the training-sample spec."""

import pytest
import torch
import torch.nn.functional as F
from tensordict import TensorDict

from onetwovla.data import keys
from onetwovla.modules import OneTwoVLALoss
from onetwovla.modules.model import OUT_DECISION_LOGITS, OUT_FLOW_PRED, OUT_FLOW_TARGET, OUT_SUFFIX_HIDDEN

B, L, H, D = 4, 6, 5, 7


def _case(model, cfg, seed=0):
    g = torch.Generator().manual_seed(seed)
    W = cfg.backbone.width
    out = TensorDict(
        {
            OUT_DECISION_LOGITS: torch.randn(B, 2, generator=g),
            OUT_SUFFIX_HIDDEN: torch.randn(B, L, W, generator=g),
            OUT_FLOW_PRED: torch.randn(B, H, D, generator=g),
            OUT_FLOW_TARGET: torch.randn(B, H, D, generator=g),
        },
        batch_size=[B],
    )
    td = TensorDict(
        {
            keys.PREFIX_TOKENS: torch.zeros(B, 3, dtype=torch.long),
            keys.SUFFIX_TOKENS: torch.randint(0, cfg.vocab_size, (B, L), generator=g),
            keys.SUFFIX_MASK: torch.tensor(
                [[1, 1, 1, 1, 1, 0], [1, 0, 0, 0, 0, 0], [1, 1, 1, 0, 0, 0], [1, 1, 1, 1, 1, 1]],
                dtype=torch.bool,
            ),
            # sample 0: BOR + text; 1: BOA + actions; 2: BOR supervised, text not (acting-interval option);
            # 3: decision IGNORE (actions on stale reasoning), text never supervised
            keys.DECISION: torch.tensor([keys.BOR, keys.BOA, keys.BOR, keys.IGNORE]),
            keys.REASONING_MASK: torch.tensor(
                [[0, 1, 1, 1, 1, 0], [0] * 6, [0] * 6, [0] * 6], dtype=torch.bool
            ),
            keys.ACTION_IS_PAD: torch.tensor([[0] * 5, [0, 0, 0, 1, 1], [0] * 5, [0] * 5], dtype=torch.bool),
            keys.ACTION_MASK: torch.tensor([False, True, False, True]),
        },
        batch_size=[B],
    )
    return td, out


def test_each_term_matches_its_definition(model, cfg):
    loss = OneTwoVLALoss(model)
    td, out = _case(model, cfg)
    res = loss.loss_from_outputs(td, out)
    # decision over samples 0, 1, 2
    logits = out[OUT_DECISION_LOGITS]
    ce = F.cross_entropy(logits[:3], td[keys.DECISION][:3])
    torch.testing.assert_close(res["loss_decision"], ce)
    # reasoning: sample 0 only, tokens 1..4 predicted from positions 0..3
    h = out[OUT_SUFFIX_HIDDEN][0, 0:4]
    tgt = td[keys.SUFFIX_TOKENS][0, 1:5]
    torch.testing.assert_close(res["loss_reasoning"], F.cross_entropy(model.lm_head(h), tgt))
    # flow: samples 1 (3 real steps) and 3 (5 real steps), per-sample means then mean
    sq = (out[OUT_FLOW_PRED] - out[OUT_FLOW_TARGET]).pow(2).mean(-1)
    expected = (sq[1, :3].mean() + sq[3].mean()) / 2
    torch.testing.assert_close(res["loss_flow"], expected)
    assert res["decision_count"] == 3 and res["reasoning_tokens"] == 4 and res["reasoning_samples"] == 1
    assert res["flow_samples"] == 2
    assert not any(k.startswith("loss_") for k in ("decision_accuracy", "reasoning_token_accuracy"))


def test_masked_entries_do_not_move_the_loss(model, cfg):
    loss = OneTwoVLALoss(model)
    td, out = _case(model, cfg)
    base = loss.loss_from_outputs(td, out)
    out2, td2 = out.clone(), td.clone()
    out2[OUT_DECISION_LOGITS][3] += 10.0  # IGNORE sample
    out2[OUT_SUFFIX_HIDDEN][1:] += 3.0  # samples without supervised text
    out2[OUT_SUFFIX_HIDDEN][0, 4:] += 3.0  # positions predicting unsupervised tokens
    out2[OUT_FLOW_PRED][1, 3:] += 5.0  # padded action steps
    out2[OUT_FLOW_PRED][0] += 5.0  # action_mask False
    td2[keys.SUFFIX_TOKENS][0, 5] = 3  # unsupervised target token
    new = loss.loss_from_outputs(td2, out2)
    for k in ("loss_decision", "loss_reasoning", "loss_flow"):
        torch.testing.assert_close(new[k], base[k])


def test_per_sample_mean_then_batch_mean_for_reasoning(model, cfg):
    loss = OneTwoVLALoss(model)
    td, out = _case(model, cfg)
    td[keys.REASONING_MASK][3] = torch.tensor([0, 1, 0, 0, 0, 0], dtype=torch.bool)
    res = loss.loss_from_outputs(td, out)
    hs = out[OUT_SUFFIX_HIDDEN]
    s0 = F.cross_entropy(model.lm_head(hs[0, 0:4]), td[keys.SUFFIX_TOKENS][0, 1:5])
    s3 = F.cross_entropy(model.lm_head(hs[3, 0:1]), td[keys.SUFFIX_TOKENS][3, 1:2])
    torch.testing.assert_close(res["loss_reasoning"], (s0 + s3) / 2)


def test_nothing_supervised_gives_zero_with_a_graph(model, cfg):
    td = cfg.fake_batch(2)
    td[keys.DECISION][:] = keys.IGNORE
    td[keys.REASONING_MASK][:] = False
    td[keys.ACTION_MASK][:] = False
    model.train()
    res = OneTwoVLALoss(model)(td)
    total = res["loss_decision"] + res["loss_reasoning"] + res["loss_flow"]
    assert total.item() == 0.0
    total.backward()  # a graph exists, grads are zero
    assert all(p.grad is None or p.grad.abs().max() == 0 for p in model.parameters())


def test_weights_scale_terms_and_bad_labels_fail(model, cfg):
    td = cfg.fake_batch(4)
    torch.manual_seed(0)
    one = OneTwoVLALoss(model)(td)
    torch.manual_seed(0)
    scaled = OneTwoVLALoss(model, decision_weight=2.0, reasoning_weight=0.5, flow_weight=3.0)(td)
    torch.testing.assert_close(scaled["loss_decision"], 2 * one["loss_decision"])
    torch.testing.assert_close(scaled["loss_reasoning"], 0.5 * one["loss_reasoning"])
    torch.testing.assert_close(scaled["loss_flow"], 3 * one["loss_flow"])
    td[keys.DECISION][0] = 5
    with pytest.raises(ValueError, match="BOA=0"):
        OneTwoVLALoss(model)(td)


def test_loss_names_missing_key(model, cfg):
    td = cfg.fake_batch(2)
    del td[keys.REASONING_MASK]
    with pytest.raises(KeyError, match="target.reasoning_mask"):
        OneTwoVLALoss(model)(td)


def test_batch_without_actions_gives_zero_flow(model, cfg):
    td = cfg.fake_batch(2)
    for k in (keys.ACTION, keys.ACTION_IS_PAD, keys.ACTION_MASK):
        del td[k]
    res = OneTwoVLALoss(model)(td)
    assert res["loss_flow"].item() == 0.0 and res["flow_samples"] == 0


def _mixed_batch(cfg, seed=0):
    """Reasoning samples, action samples, and an action sample carrying unsupervised suffix text."""
    td = cfg.fake_batch(6, seed=seed)  # even rows reason, odd rows act (the decision token alone)
    td[keys.ACTION_MASK][4] = True  # row 4 supervises reasoning and actions
    td[keys.SUFFIX_MASK][3, :5] = True  # row 3 acts and carries unsupervised suffix text
    td[keys.DECISION][3] = keys.IGNORE
    return td


def test_split_passes_match_one_joint_pass(model, cfg):
    """Reasoning and action samples in two passes give the joint pass's terms and gradients."""
    td = _mixed_batch(cfg)
    model.train()
    results, grads = [], []
    for split in (False, True):
        model.zero_grad()
        torch.manual_seed(3)  # the same flow noise and times for both
        res = OneTwoVLALoss(model, split_passes=split)(td)
        (res["loss_decision"] + res["loss_reasoning"] + res["loss_flow"]).backward()
        results.append(res)
        grads.append({n: p.grad.clone() for n, p in model.named_parameters() if p.grad is not None})
    joint, split = results
    assert td[keys.SUFFIX_TOKENS].shape[1] == 12  # the batch itself is not cut
    assert joint["reasoning_samples"] == 3 and joint["flow_samples"] == 4 and joint["decision_count"] == 5
    for k in joint.keys():
        torch.testing.assert_close(split[k], joint[k], rtol=1e-5, atol=1e-6, msg=f"term {k}")
    assert grads[0].keys() == grads[1].keys()
    for n in grads[0]:
        torch.testing.assert_close(grads[1][n], grads[0][n], rtol=1e-4, atol=1e-6, msg=f"grad {n}")


def test_split_passes_with_one_kind_of_sample(model, cfg):
    """A batch of action samples alone, or reasoning samples alone, takes the same path."""
    for rows in ([1, 3, 5], [0, 2, 4]):
        td = _mixed_batch(cfg)[torch.tensor(rows)]
        torch.manual_seed(1)
        joint = OneTwoVLALoss(model, split_passes=False)(td)
        torch.manual_seed(1)
        split = OneTwoVLALoss(model)(td)
        for k in ("loss_decision", "loss_reasoning", "loss_flow", "flow_samples", "reasoning_samples"):
            torch.testing.assert_close(split[k], joint[k], rtol=1e-5, atol=1e-6)
