"""The module-path inference of :class:`~onetwovla.modules.OneTwoVLA`: the computation the fused
inference weights (``GemmaModel.fused``) replaced, kept as the reference that tests and
``benchmarks/model_latency.py --inference-ab`` compare the fused path against.

The ``nn.Module`` experts (the layers training runs) attend under a boolean mask, and every flow
step or decoded token rebuilds its inputs, as the model did before the fused path.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

from onetwovla.modules.action_expert import euler_integrate
from onetwovla.modules.backbone import mixture_forward
from onetwovla.modules.cache import GrowingKV, PrefixCache, ReadOnlyKV, RecordKV
from onetwovla.modules.model import OneTwoVLA

__all__ = ["reference_encode_prefix", "reference_reasoning", "reference_sample_actions"]


@torch.no_grad()
def reference_encode_prefix(model: OneTwoVLA, td: TensorDictBase) -> PrefixCache:
    """``OneTwoVLA.encode_prefix`` on the module experts (the computation before the fused path)."""
    embeds, pad, last = model.embed_prefix(td)
    B, L = pad.shape
    mask = (pad[:, None, :] & pad[:, :, None]) | torch.eye(L, dtype=torch.bool)[None]
    pos, start = model.positions(pad)
    rec = RecordKV()
    (out,) = mixture_forward([model.backbone], [embeds], [pos], mask, rec)
    hidden = out[torch.arange(B), last]
    return PrefixCache(torch.stack(rec.k, 1), torch.stack(rec.v, 1), pad, start, hidden, embeds)


@torch.no_grad()
def reference_sample_actions(model: OneTwoVLA, cache: PrefixCache, state: torch.Tensor, noise: torch.Tensor):
    """``OneTwoVLA.sample_actions`` (cached) on the module experts."""
    state_n = model.normalize_state(state.float())
    B, Ne = state.shape[0], model.flow.num_tokens
    pos = cache.next_pos[:, None] + torch.arange(Ne)[None]
    kv = ReadOnlyKV(cache.k, cache.v)
    mask = torch.cat(
        [cache.mask[:, None, :].expand(B, Ne, -1), model.flow.block_mask(B, state.device)], dim=2
    )

    def velocity(x, t):
        experts, tokens = [model.backbone, model.expert], [None, model.flow.embed(state_n, x, t)]
        return model.flow.velocity(mixture_forward(experts, tokens, [None, pos], mask, kv)[1])

    return model.unnormalize_action(euler_integrate(velocity, noise, model.config.num_flow_steps))


@torch.no_grad()
def reference_reasoning(model: OneTwoVLA, cache: PrefixCache, n: int) -> torch.Tensor:
    """Greedy ``OneTwoVLA.generate_reasoning`` (cached, no stop at [EOS]) on the module backbone."""
    kv = GrowingKV(cache, n)
    cur = torch.full((cache.batch_size,), model.config.bor_id, dtype=torch.long)
    out = []
    for step in range(n):
        pos = (cache.next_pos + step)[:, None]
        mask = kv.key_mask(1)[:, None, :]
        (h,) = mixture_forward([model.backbone], [model.backbone.embed(cur[:, None])], [pos], mask, kv)
        kv.advance()
        cur = model.lm_head(h[:, -1]).argmax(-1)
        out.append(cur)
    return torch.stack(out, 1)
