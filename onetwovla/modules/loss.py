"""Training loss of OneTwoVLA (paper Sec. 3.1 and Appendix "Robot Data Intervals").

The forward of :class:`~onetwovla.modules.model.OneTwoVLA` gives three terms, each masked per
sample as the training-sample spec says (by default in two passes, one over the samples that
supervise reasoning text and one over the rest with their suffix cut to the decision token: the
same terms as one joint pass, see ``OneTwoVLALoss.forward``):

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
        split_passes: run reasoning-text samples and the other samples as two model passes (the
            same loss, less padding; ``method.loss.split_passes=false`` in the recipes for one pass).
        flow_draws: flow-matching draws (noise and time) per sample, run as that many
            action-expert blocks beside one prefix pass; the flow term averages them
            (``method.loss.flow_draws`` in the recipes).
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
        split_passes: bool = True,
        flow_draws: int = 1,
    ) -> None:
        super().__init__()
        if int(flow_draws) < 1:
            raise ValueError(f"OneTwoVLALoss: flow_draws must be >= 1, got {flow_draws}")
        self.flow_draws = int(flow_draws)
        self.model = model
        self.decision_weight = float(decision_weight)
        self.reasoning_weight = float(reasoning_weight)
        self.flow_weight = float(flow_weight)
        self.split_passes = bool(split_passes)

    def _get(self, td: TensorDictBase, name: str) -> torch.Tensor:
        key = getattr(self.tensor_keys, name)
        if key not in td.keys(include_nested=True):
            raise KeyError(f"OneTwoVLALoss needs key {key!r} ({name}); not in the batch")
        return td.get(key)

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        """Loss terms of one batch.

        With ``split_passes`` (the default) the samples that supervise reasoning text run as one
        model pass and the others as a second pass with their suffix cut to the decision token:
        nothing in the loss reads an unsupervised suffix token (the action tokens neither attend to
        the suffix nor take positions from it, the decision is read at [EOP]), so the terms are the
        same as one joint pass, while action samples stop paying for the batch's longest reasoning
        (``benchmarks/train_step.py``). The flow noise and times are drawn for the whole batch
        first, in the order the joint pass draws them, so both give the same numbers for a seed."""
        td = tensordict
        if not self.split_passes:
            return self.loss_from_outputs(td, self.model(td, flow_draws=self.flow_draws))
        text = self._text_samples(td)
        noise = time = None
        if keys.ACTION in td.keys():
            action = td.get(keys.ACTION)
            noise, time = self.model.flow.training_draws(action.shape, action.device, self.flow_draws)
        stats = []
        for sel in (text, ~text):
            if not bool(sel.any()):
                continue
            part = td[sel]  # a new TensorDict: setting its entries leaves the batch alone
            if sel is not text:  # only the decision token of these suffixes is ever read
                tk = self.tensor_keys
                for k in (tk.suffix_tokens, tk.suffix_mask, tk.reasoning_mask):
                    part.set(k, part.get(k)[:, :1])
            kwargs = {}
            if noise is not None:
                if keys.ACTION_MASK in part.keys() and not bool(part.get(keys.ACTION_MASK).any()):
                    part = part.exclude(keys.ACTION)  # no sample of this pass supervises actions
                else:
                    kwargs = {"noise": noise[sel], "time": time[sel]}
            stats.append(self._per_sample(part, self.model(part, **kwargs)))
        return self._reduce({k: _cat([s[k] for s in stats]) for k in stats[0]})

    def _text_samples(self, td: TensorDictBase) -> torch.Tensor:
        """(B,) True where the sample supervises at least one reasoning token."""
        r_mask = self._get(td, "reasoning_mask").bool() & self._get(td, "suffix_mask").bool()
        return r_mask[:, 1:].any(-1)

    def loss_from_outputs(self, td: TensorDictBase, out: TensorDictBase) -> TensorDict:
        """The loss terms from a batch and the model's training-forward outputs."""
        return self._reduce(self._per_sample(td, out))

    def _per_sample(self, td: TensorDictBase, out: TensorDictBase) -> dict[str, torch.Tensor]:
        """Per-sample terms and masks of one model pass (``_reduce`` turns them into the losses)."""
        # --- decision: 2-way cross-entropy at [EOP]
        logits = out.get(OUT_DECISION_LOGITS)  # (B, 2)
        target = self._get(td, "decision").long()  # (B,)
        supervised = target != keys.IGNORE
        if bool(((target != keys.IGNORE) & (target != keys.BOA) & (target != keys.BOR)).any()):
            raise ValueError(f"{self.tensor_keys.decision}: labels must be BOA=0, BOR=1 or IGNORE=-1")
        ce = F.cross_entropy(logits.float(), target.clamp_min(0), reduction="none")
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
        anchor = 0.0 * logits.sum() + 0.0 * hidden.sum()  # keeps a graph when a term has no samples

        # --- flow matching
        B = logits.shape[0]
        flow = logits.new_zeros(B, dtype=torch.float32)
        use = torch.zeros(B, dtype=torch.bool, device=logits.device)
        if OUT_FLOW_PRED in out.keys():
            pred, tgt = out.get(OUT_FLOW_PRED), out.get(OUT_FLOW_TARGET)
            is_pad = self._get(td, "action_is_pad").bool()
            flow, n_real = flow_loss_per_sample(pred.float(), tgt.float(), is_pad)
            use = self._get(td, "action_mask").bool() & (n_real > 0)
            anchor = anchor + 0.0 * pred.sum()
        return {
            "ce": ce,
            "supervised": supervised,
            "correct": correct,
            "reasoning": token_ce.sum(-1) / n_tok.clamp_min(1),
            "n_tok": n_tok,
            "tok_ok": token_ok.sum(-1),
            "flow": flow,
            "flow_use": use,
            "anchor": anchor,
        }

    def _reduce(self, s: dict[str, torch.Tensor]) -> TensorDict:
        """Per-sample means, then means over the samples each term supervises."""
        anchor = s["anchor"].sum()
        loss_decision = _masked_mean(s["ce"], s["supervised"])
        has_text = s["n_tok"] > 0
        loss_reasoning = _masked_mean(s["reasoning"], has_text)
        if not bool(has_text.any()):
            loss_reasoning = loss_reasoning + anchor
        loss_flow = _masked_mean(s["flow"], s["flow_use"])
        if not bool(s["flow_use"].any()):
            loss_flow = loss_flow + anchor
        n_dec = s["supervised"].sum()
        n_tok = s["n_tok"].sum()
        result = {
            "loss_decision": self.decision_weight * loss_decision,
            "loss_reasoning": self.reasoning_weight * loss_reasoning,
            "loss_flow": self.flow_weight * loss_flow,
            "decision_accuracy": (s["correct"].sum() / n_dec.clamp_min(1)).detach().float(),
            "decision_count": n_dec,
            "reasoning_token_accuracy": (s["tok_ok"].sum() / n_tok.clamp_min(1)).detach().float(),
            "reasoning_tokens": n_tok,
            "reasoning_samples": has_text.sum(),
            "flow_samples": s["flow_use"].sum(),
        }
        return TensorDict(
            {k: v.detach() if not k.startswith("loss_") else v for k, v in result.items()}, batch_size=[]
        )


def _cat(values: list[torch.Tensor]) -> torch.Tensor:
    return torch.stack(values) if values[0].dim() == 0 else torch.cat(values)
