"""A tiny model trained on a handful of samples reproduces their decisions, reasoning and actions."""

import torch
from tensordict import TensorDict

from onetwovla.data import keys
from onetwovla.modules import OneTwoVLA, OneTwoVLAConfig, OneTwoVLALoss

STEPS = 300


def _samples(cfg: OneTwoVLAConfig, g: torch.Generator) -> tuple[TensorDict, list]:
    B, Lp, Ls = 6, 8, 9
    K, H = cfg.max_objects, cfg.action_horizon
    reasons = [[10, 11, 12, 13, 14, 15, 16], [20, 12, 21], [30, 31, 30, 31, 32]]  # per BOR sample
    prefix = torch.full((B, Lp), cfg.pad_id)
    pmask = torch.zeros(B, Lp, dtype=torch.bool)
    suffix = torch.full((B, Ls), cfg.pad_id)
    smask = torch.zeros(B, Ls, dtype=torch.bool)
    rmask = torch.zeros(B, Ls, dtype=torch.bool)
    for i in range(B):
        n = 4 + i % 4
        prefix[i, :n] = torch.tensor(
            [cfg.bos_id, *torch.randint(40, 100, (n - 2,), generator=g).tolist(), cfg.eop_id]
        )
        pmask[i, :n] = True
        if i < 3:
            text = [cfg.bor_id, *reasons[i], cfg.eos_id]
            rmask[i, 1 : len(text)] = True
        else:
            text = [cfg.boa_id]
        suffix[i, : len(text)] = torch.tensor(text)
        smask[i, : len(text)] = True
    objects = torch.zeros(B, K, cfg.object_dim)
    objects[:, :, keys.OBJ_CATEGORY] = torch.randint(
        1, cfg.num_object_categories + 1, (B, K), generator=g
    ).float()
    objects[:, :, keys.OBJ_VISIBLE] = 1.0
    objects[:, :, keys.OBJ_FEATURES :] = torch.randn(B, K, cfg.object_dim - 2, generator=g)
    td = TensorDict(
        {
            keys.OBJECTS: objects,
            keys.REF_OBJECTS: objects.flip(1),
            keys.STATE: torch.randn(B, cfg.state_history, cfg.state_dim, generator=g) * 0.1 + 0.3,
            keys.PREFIX_TOKENS: prefix,
            keys.PREFIX_MASK: pmask,
            keys.SUFFIX_TOKENS: suffix,
            keys.SUFFIX_MASK: smask,
            keys.DECISION: torch.tensor([keys.BOR] * 3 + [keys.BOA] * 3),
            keys.REASONING_MASK: rmask,
            keys.ACTION: torch.randn(B, H, cfg.action_dim, generator=g) * 0.05 + 0.02,  # raw units
            keys.ACTION_IS_PAD: torch.zeros(B, H, dtype=torch.bool),
            keys.ACTION_MASK: torch.tensor([False] * 3 + [True] * 3),
        },
        batch_size=[B],
    )
    td[keys.ACTION_IS_PAD][5, H - 2 :] = True
    return td, reasons


def test_tiny_model_memorises_decisions_reasoning_and_actions():
    torch.manual_seed(0)
    cfg = OneTwoVLAConfig.tiny(max_objects=3, action_horizon=4)
    g = torch.Generator().manual_seed(0)
    td, reasons = _samples(cfg, g)
    model = OneTwoVLA(cfg)
    a = td[keys.ACTION][3:]
    model.set_normalization(
        {
            keys.ACTION: {"mean": a.mean((0, 1)), "std": a.std((0, 1))},
            keys.STATE: {"mean": td[keys.STATE].mean((0, 1)), "std": td[keys.STATE].std((0, 1))},
        }
    )
    loss_fn = OneTwoVLALoss(model)
    batch = torch.cat([td] * 4)  # four noise/time draws per sample and step: a steadier flow loss
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3, weight_decay=0.0)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, STEPS)
    model.train()
    for _ in range(STEPS):
        losses = loss_fn(batch)
        total = losses["loss_decision"] + losses["loss_reasoning"] + losses["loss_flow"]
        opt.zero_grad()
        total.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        sched.step()
    model.eval()
    with torch.no_grad():
        cache = model.encode_prefix(td)
        decision = model.decision_logits(cache).argmax(-1)
        text = model.generate_reasoning(cache, max_new_tokens=12)
        actions = model.sample_actions(
            cache,
            td[keys.STATE],
            num_steps=10,
            noise=torch.randn(6, 4, 7, generator=torch.Generator().manual_seed(1)),
        )
    assert decision.tolist() == td[keys.DECISION].tolist()
    for i, reason in enumerate(reasons):
        assert text.lengths[i] == len(reason)
        assert text.tokens[i, : len(reason)].tolist() == reason
    real = ~td[keys.ACTION_IS_PAD][3:]
    err = ((actions[3:] - td[keys.ACTION][3:]) / model.action_std).abs()[real]  # in action stds
    assert err.mean() < 0.15 and err.max() < 0.8, (err.mean(), err.max())
