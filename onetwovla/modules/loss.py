"""Training loss of OneTwoVLA (paper Sec. 3.1 and Appendix "Robot Data Intervals").

One forward pass of :class:`~onetwovla.modules.model.OneTwoVLA` gives three terms, each masked per
sample as the training-sample spec says:

* ``loss_decision`` - cross-entropy of ``[BOA]`` vs ``[BOR]`` at [EOP] over samples whose
  ``target.decision`` is not ``IGNORE`` (case (c) of the appendix leaves it unsupervised).
* ``loss_reasoning`` - next-token cross-entropy over the full vocabulary on suffix tokens marked in
  ``target.reasoning_mask`` (token j predicted from position j-1); averaged per sample over its
  supervised tokens, then over the samples that have any.
* ``loss_flow`` - flow-matching MSE on the velocity, averaged per sample over real steps
  (``~action_is_pad``) and then over samples with ``target.action_mask``.

Diagnostics (no ``loss_`` prefix, detached): decision accuracy/count, reasoning token accuracy,
token and sample counts, flow sample count.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from tensordict import TensorDict, TensorDictBase
from torchrl.objectives import LossModule

from onetwovla.data import keys
from onetwovla.modules.action_expert import flow_loss_per_sample
from onetwovla.modules.model import (
    OUT_DECISION_LOGITS,
    OUT_FLOW_PRED,
    OUT_FLOW_TARGET,
    OUT_SUFFIX_HIDDEN,
    OneTwoVLA,
)


def _masked_mean(values: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """Mean of ``values`` over entries with ``weight`` True; 0 (with a graph) when there are none."""
    w = weight.to(values.dtype)
    return (values * w).sum() / w.sum().clamp_min(1.0)


class OneTwoVLALoss(LossModule):
    """TorchRL loss: ``loss(td) -> TensorDict(loss_decision, loss_reasoning, loss_flow, diagnostics)``.

    Args:
        model: the OneTwoVLA model.
        decision_weight, reasoning_weight, flow_weight: multipliers of the three terms (the public
            code weights text and flow 1:1).
    """

    @dataclass
    class _AcceptedKeys:
        prefix_tokens: str = keys.PREFIX_TOKENS
        suffix_tokens: str = keys.SUFFIX_TOKENS
        suffix_mask: str = keys.SUFFIX_MASK
        decision: str = keys.DECISION
        reasoning_mask: str = keys.REASONING_MASK
        action: str = keys.ACTION
        action_is_pad: str = keys.ACTION_IS_PAD
        action_mask: str = keys.ACTION_MASK

    default_keys = _AcceptedKeys
    out_keys = ["loss_decision", "loss_reasoning", "loss_flow"]

    def __init__(
        self,
        model: OneTwoVLA,
        decision_weight: float = 1.0,
        reasoning_weight: float = 1.0,
        flow_weight: float = 1.0,
    ) -> None:
        super().__init__()
        self.model = model
        self.decision_weight = float(decision_weight)
        self.reasoning_weight = float(reasoning_weight)
        self.flow_weight = float(flow_weight)

    def _get(self, td: TensorDictBase, name: str) -> torch.Tensor:
        key = getattr(self.tensor_keys, name)
        if key not in td.keys(include_nested=True):
            raise KeyError(f"OneTwoVLALoss needs key {key!r} ({name}); not in the batch")
        return td.get(key)

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        out = self.model(tensordict)
        return self.loss_from_outputs(tensordict, out)

    def loss_from_outputs(self, td: TensorDictBase, out: TensorDictBase) -> TensorDict:
        """The loss terms from a batch and the model's training-forward outputs."""
        # --- decision: 2-way cross-entropy at [EOP]
        logits = out.get(OUT_DECISION_LOGITS)  # (B, 2)
        target = self._get(td, "decision").long()  # (B,)
        supervised = target != keys.IGNORE
        if bool(((target != keys.IGNORE) & (target != keys.BOA) & (target != keys.BOR)).any()):
            raise ValueError(f"{self.tensor_keys.decision}: labels must be BOA=0, BOR=1 or IGNORE=-1")
        ce = F.cross_entropy(logits.float(), target.clamp_min(0), reduction="none")
        loss_decision = _masked_mean(ce, supervised)
        correct = (logits.argmax(-1) == target) & supervised

        # --- reasoning: next-token CE on supervised suffix positions only
        s_tok = self._get(td, "suffix_tokens")
        r_mask = self._get(td, "reasoning_mask").bool() & self._get(td, "suffix_mask").bool()
        r_mask = r_mask.clone()
        r_mask[:, 0] = False  # token 0 (the decision) is never a reasoning target
        hidden = out.get(OUT_SUFFIX_HIDDEN)  # (B, L_s, W)
        sel = r_mask[:, 1:]  # (B, L_s - 1): target j+1 predicted from position j
        token_ce = torch.zeros(sel.shape, dtype=torch.float32, device=hidden.device)
        token_ok = torch.zeros(sel.shape, dtype=torch.bool, device=hidden.device)
        if bool(sel.any()):
            tok_logits = self.model.lm_head(hidden[:, :-1][sel]).float()  # (N, V)
            tok_target = s_tok[:, 1:][sel]
            token_ce = token_ce.masked_scatter(sel, F.cross_entropy(tok_logits, tok_target, reduction="none"))
            token_ok = token_ok.masked_scatter(sel, tok_logits.argmax(-1) == tok_target)
        n_tok = sel.sum(-1)  # (B,)
        per_sample = token_ce.sum(-1) / n_tok.clamp_min(1)
        has_text = n_tok > 0
        loss_reasoning = _masked_mean(per_sample, has_text)
        if not bool(sel.any()):
            loss_reasoning = loss_reasoning + 0.0 * hidden.sum()  # keep the graph

        # --- flow matching
        result: dict[str, torch.Tensor] = {}
        if OUT_FLOW_PRED in out.keys():
            pred, tgt = out.get(OUT_FLOW_PRED), out.get(OUT_FLOW_TARGET)
            is_pad = self._get(td, "action_is_pad").bool()
            per, n_real = flow_loss_per_sample(pred.float(), tgt.float(), is_pad)
            use = self._get(td, "action_mask").bool() & (n_real > 0)
            loss_flow = _masked_mean(per, use)
            if not bool(use.any()):
                loss_flow = loss_flow + 0.0 * pred.sum()
            result["flow_samples"] = use.sum()
        else:
            loss_flow = logits.new_zeros(()) + 0.0 * logits.sum()
            result["flow_samples"] = torch.zeros((), dtype=torch.long)

        n_dec = supervised.sum()
        result.update(
            loss_decision=self.decision_weight * loss_decision,
            loss_reasoning=self.reasoning_weight * loss_reasoning,
            loss_flow=self.flow_weight * loss_flow,
            decision_accuracy=(correct.sum() / n_dec.clamp_min(1)).detach().float(),
            decision_count=n_dec,
            reasoning_token_accuracy=(token_ok.sum() / n_tok.sum().clamp_min(1)).detach().float(),
            reasoning_tokens=n_tok.sum(),
            reasoning_samples=has_text.sum(),
        )
        return TensorDict(
            {k: v.detach() if not k.startswith("loss_") else v for k, v in result.items()}, batch_size=[]
        )
