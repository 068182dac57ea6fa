"""Flow-matching action head of the action expert (paper Sec. 3.1; pi0's action expert).

Suffix tokens of the action expert: **one state token** (the whole proprio history, T_s x D_s,
flattened and projected by ``state_proj``: pi0's single state token, so a pi0 checkpoint's layout
is kept up to the input width) followed by ``H_a`` action tokens. An action token is
``action_time_mlp_out(silu(action_time_mlp_in([action_in_proj(x_t), sincos(t)])))``.

Flow matching as in pi0: ``t ~ Beta(1.5, 1) * 0.999 + 0.001``, ``x_t = t * noise + (1 - t) * actions``,
the network predicts the velocity ``u = noise - actions``; sampling integrates with Euler from
``t = 1`` (noise) to ``t = 0`` (actions). Actions and proprio are normalised inside the model.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from onetwovla.modules.config import OneTwoVLAConfig


def sinusoidal_time_embedding(t: Tensor, dim: int, min_period: float, max_period: float) -> Tensor:
    """Sine-cosine embedding of scalar times.  (B,) -> (B, dim)"""
    if t.ndim != 1:
        raise ValueError(f"flow time must have shape (B,), got {tuple(t.shape)}")
    fraction = torch.linspace(0.0, 1.0, dim // 2, dtype=torch.float64, device=t.device)
    period = min_period * (max_period / min_period) ** fraction
    angle = (2 * math.pi / period)[None] * t.double()[:, None]  # (B, dim/2)
    return torch.cat([angle.sin(), angle.cos()], dim=-1).float()


class FlowMatchingHead(nn.Module):
    """Input/output projections of the action expert (names as pi0's ``PI0Pytorch``)."""

    def __init__(self, cfg: OneTwoVLAConfig) -> None:
        super().__init__()
        self.cfg = cfg
        w = cfg.expert.width
        self.state_proj = nn.Linear(cfg.state_history * cfg.state_dim, w)
        self.action_in_proj = nn.Linear(cfg.action_dim, w)
        self.action_time_mlp_in = nn.Linear(2 * w, w)
        self.action_time_mlp_out = nn.Linear(w, w)
        self.action_out_proj = nn.Linear(w, cfg.action_dim)

    @property
    def num_tokens(self) -> int:
        """Action-expert tokens: one state token + the action horizon."""
        return 1 + self.cfg.action_horizon

    def embed(self, state: Tensor, x_t: Tensor, t: Tensor) -> Tensor:
        """Normalised state (B, T_s, D_s), noisy actions (B, H_a, D_a), time (B,) -> (B, 1 + H_a, W_e)"""
        return torch.cat([self.state_tokens(state), self.action_tokens(x_t, t)], dim=1)

    def state_tokens(self, state: Tensor) -> Tensor:
        """Normalised state (B, T_s, D_s) -> the state token (B, 1, W_e)."""
        return self.state_proj(state.reshape(state.shape[0], -1))[:, None]

    def action_tokens(self, x_t: Tensor, t: Tensor) -> Tensor:
        """Noisy actions (B, H_a, D_a) at flow time (B,) -> action tokens (B, H_a, W_e)."""
        act = self.action_in_proj(x_t)  # (B, H_a, W_e)
        temb = sinusoidal_time_embedding(t, act.shape[-1], self.cfg.time_min_period, self.cfg.time_max_period)
        temb = temb.to(act.dtype)[:, None].expand_as(act)
        return self.action_time_mlp_out(F.silu(self.action_time_mlp_in(torch.cat([act, temb], dim=-1))))

    def velocity(self, expert_out: Tensor) -> Tensor:
        """Expert outputs (B, 1 + H_a, W_e) -> predicted velocity (B, H_a, D_a)."""
        return self.action_out_proj(expert_out[:, 1:])

    def block_mask(self, batch_size: int, device: torch.device, copies: int = 1) -> Tensor:
        """(B, n, n) attention inside the action-expert block (pi0), ``n = copies * (1 + H_a)``: the
        state token sees itself; action tokens see the state and every action token. With several
        ``copies`` (several flow draws of one prefix in training) each copy sees only itself."""
        n = self.num_tokens
        m = torch.ones(n, n, dtype=torch.bool, device=device)
        m[0, 1:] = False
        if copies > 1:
            m = torch.block_diag(*[m] * copies)
        return m[None].expand(batch_size, *m.shape)

    def training_draws(
        self, action_shape: torch.Size, device: torch.device, draws: int = 1
    ) -> tuple[Tensor, Tensor]:
        """Noise and flow times of one training batch, from the global RNG in that order (the
        model's forward and the loss's split passes draw through here alike): (B, H_a, D_a) and
        (B,), or with ``draws`` > 1 draws per sample (B, draws, H_a, D_a) and (B, draws)."""
        B = action_shape[0]
        if draws < 1:
            raise ValueError(f"flow draws per training sample must be >= 1, got {draws}")
        if draws == 1:
            noise = torch.randn(action_shape, dtype=torch.float32, device=device)
            return noise, self.sample_time(B, device)
        noise = torch.randn((B, draws, *action_shape[1:]), dtype=torch.float32, device=device)
        return noise, self.sample_time(B * draws, device).view(B, draws)

    def sample_time(self, batch_size: int, device: torch.device) -> Tensor:
        """Flow times ``Beta(alpha, beta) * scale + offset`` from the global RNG.  (B,)"""
        c = self.cfg
        beta = torch.distributions.Beta(torch.tensor(c.time_beta_alpha), torch.tensor(c.time_beta_beta))
        t = beta.sample((batch_size,))
        return (t * c.time_scale + c.time_offset).to(device=device, dtype=torch.float32)


def flow_loss_per_sample(pred: Tensor, target: Tensor, action_is_pad: Tensor) -> tuple[Tensor, Tensor]:
    """Mean squared velocity error per sample over real (non-padded) steps.

    pred, target (B, H_a, D_a), or (B, K, H_a, D_a) for K flow draws per sample (averaged over the
    draws); action_is_pad (B, H_a) -> loss (B,), real-step count (B,)
    """
    real = (~action_is_pad).to(pred.dtype)  # (B, H_a)
    sq = (pred - target).pow(2).mean(-1)  # (B, H_a) or (B, K, H_a)
    if sq.ndim == 3:
        sq = sq.mean(1)
    n = real.sum(-1)
    return (sq * real).sum(-1) / n.clamp_min(1.0), n


def euler_integrate(velocity_fn, noise: Tensor, num_steps: int) -> Tensor:
    """Integrate ``dx/dt = v(x, t)`` from t=1 (noise) to t=0 with ``num_steps`` Euler steps."""
    if num_steps <= 0:
        raise ValueError(f"num_steps must be positive, got {num_steps}")
    dt = -1.0 / num_steps
    x = noise
    B = noise.shape[0]
    for step in range(num_steps):
        t = torch.full((B,), 1.0 + step * dt, dtype=torch.float32, device=noise.device)
        x = x + dt * velocity_fn(x, t)
    return x
