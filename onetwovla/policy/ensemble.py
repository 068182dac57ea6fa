"""Temporal ensembling of overlapping action chunks (paper appendix "Deployment"; ACT, Zhao et al. 2023).

A new chunk of ``H`` actions arrives every ``N`` control steps. At step ``t`` every stored chunk
that still covers ``t`` proposes its action for ``t``; the executed action is their weighted mean
with ACT's exponential weights ``w_i = exp(-k * i)``, ``i = 0`` for the oldest proposal. ``k > 0``
favours older chunks (smoother), ``k < 0`` newer ones (more reactive), ``k = 0`` is a plain mean.

Timeline for ``H = 4``, ``N = 2`` (each row a chunk, columns control steps)::

    step      0   1   2   3   4   5
    chunk@0  a0  a1  a2  a3
    chunk@2          b0  b1  b2  b3
    executed a0  a1  w0*a2+w1*b0 ...

State per env (tensors, so it travels in the tensordict): ``chunks (M, H, D)`` with the newest
chunk in slot 0 and ``age (M,)``, the steps since each chunk was produced (``-1`` = empty slot).
"""

from __future__ import annotations

import math

import torch


def slots_needed(horizon: int, every: int) -> int:
    """Chunks that can overlap one step: ``ceil(H / N)``."""
    return max(1, math.ceil(horizon / max(1, every)))


def push(chunks: torch.Tensor, age: torch.Tensor, new: torch.Tensor, mask: torch.Tensor) -> None:
    """Insert ``new (B, H, D)`` as the newest chunk of the envs where ``mask (B,)`` is set (in place).

    ``chunks (B, M, H, D)``, ``age (B, M)``; the oldest slot falls off the end.
    """
    if not mask.any():
        return
    idx = mask.nonzero().squeeze(-1)
    c = chunks[idx]
    a = age[idx]
    c = torch.cat([new[idx].unsqueeze(1).to(c), c[:, :-1]], dim=1)  # (b, M, H, D)
    a = torch.cat([torch.zeros_like(a[:, :1]), a[:, :-1]], dim=1)  # (b, M)
    chunks[idx] = c
    age[idx] = a


def clear(age: torch.Tensor, mask: torch.Tensor) -> None:
    """Forget every stored chunk of the envs where ``mask`` is set (in place)."""
    age[mask] = -1


def proposals(chunks: torch.Tensor, age: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Each slot's action for this step ``(B, M, D)`` and whether the slot covers it ``(B, M)``."""
    B, M, H, D = chunks.shape
    valid = (age >= 0) & (age < H)
    a_idx = age.clamp(0, H - 1)
    return torch.gather(chunks, 2, a_idx[:, :, None, None].expand(B, M, 1, D)).squeeze(2), valid


def current(chunks: torch.Tensor, age: torch.Tensor, k: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Ensembled action for this step ``(B, D)`` and whether any chunk covered it ``(B,)``."""
    props, valid = proposals(chunks, age)
    # rank 0 = oldest valid proposal (largest age), as in ACT
    older = (age[:, None, :] > age[:, :, None]) & valid[:, None, :]  # (B, M, M): slot j older than slot m
    rank = older.sum(-1).to(chunks.dtype)  # (B, M)
    w = torch.exp(-k * rank) * valid.to(chunks.dtype)
    denom = w.sum(-1, keepdim=True)
    action = (w[..., None] * props).sum(1) / denom.clamp_min(1e-12)
    return action, valid.any(-1)


def agree(chunks: torch.Tensor, age: torch.Tensor, split: float, dim: int = -1) -> torch.Tensor:
    """``(B,)``: every chunk covering this step proposes column ``dim`` on the same side of ``split``
    (all above it, or none). True where no chunk covers the step."""
    props, valid = proposals(chunks, age)
    col = props[..., dim]  # (B, M)
    above = (col > split) & valid
    below = (col <= split) & valid
    return ~(above.any(-1) & below.any(-1))


def advance(age: torch.Tensor) -> None:
    """One control step passes (in place)."""
    age[age >= 0] += 1
