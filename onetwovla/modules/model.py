"""The OneTwoVLA model: one backbone that reasons or acts, plus a flow-matching action expert.

Paper Sec. 3.1 and Fig. 3, instantiated on pi0. The token sequence of one sample is::

    backbone tokens                                                   action-expert tokens
    [ obs (current, reference), s | [BOS] text [EOP] pad ] [ [BOR] reasoning [EOS] pad ] [ s | a_1 .. a_H ]
      prefix: bidirectional                               suffix: causal, sees prefix    see prefix + block

The prefix never sees the suffix text or the state/action tokens; state/action tokens never see
the suffix text. The decision (``[BOA]`` vs ``[BOR]``) is read from the language head at the last
real prefix token ([EOP]). At inference (Algorithm 1) the prefix is encoded once
(:meth:`OneTwoVLA.encode_prefix`) and the cache serves the decision, every decoded reasoning token
and every denoising step.

>>> cfg = OneTwoVLAConfig.tiny()
>>> model = OneTwoVLA(cfg).eval()
>>> batch = cfg.fake_batch(2)
>>> cache = model.encode_prefix(batch)
>>> model.decision_logits(cache).shape
torch.Size([2, 2])
>>> model.sample_actions(cache, batch["observation.state"]).shape
torch.Size([2, 8, 7])
"""

from __future__ import annotations

import json
import logging
from collections.abc import Mapping
from pathlib import Path
from typing import Any, NamedTuple

import torch
import torch.nn.functional as F
from safetensors.torch import load_model, save_model
from tensordict import TensorDict, TensorDictBase
from torch import Tensor, nn

from onetwovla.data import keys
from onetwovla.modules.action_expert import FlowMatchingHead, euler_integrate
from onetwovla.modules.backbone import GemmaModel, attention_bias, mixture_forward, rope_cos_sin
from onetwovla.modules.cache import GrowingKV, PrefixCache, ReadOnlyKV, RecordKV
from onetwovla.modules.config import OneTwoVLAConfig
from onetwovla.modules.objects import ObjectEncoder
from onetwovla.modules.vision import build_vision_encoder

logger = logging.getLogger(__name__)

WEIGHTS_NAME = "model.safetensors"
CONFIG_NAME = "config.json"
TOKENIZER_DIR = "tokenizer"
CONSTANT_STD = 1e-6
"""Std below which a proprio/action dimension counts as constant (see ``set_normalization``)."""

# Training-forward output keys (read by OneTwoVLALoss).
OUT_DECISION_LOGITS = "decision_logits"
OUT_SUFFIX_HIDDEN = "suffix_hidden"
OUT_FLOW_PRED = "flow_pred"
OUT_FLOW_TARGET = "flow_target"
OUT_FLOW_TIME = "flow_time"

# Where our parameters live in openpi's / LeRobot's PyTorch pi0 (``PI0Pytorch``) state dict.
# Differences to account for when loading: pi0 pads state/action widths to 32 and has one state
# row (our ``flow.state_proj`` takes T_s x D_s), and the decision/end-of-prefix ids reuse tokens.
PI0_PARAMETER_PREFIXES: dict[str, str] = {
    "backbone.": "paligemma_with_expert.paligemma.model.language_model.",
    "lm_head.": "paligemma_with_expert.paligemma.lm_head.",
    "expert.": "paligemma_with_expert.gemma_expert.model.",
    "vision.": "paligemma_with_expert.paligemma.model.vision_tower.vision_model.",
    "vision_projector.": "paligemma_with_expert.paligemma.model.multi_modal_projector.linear.",
    "flow.": "",
}


def pi0_parameter_name(name: str) -> str:
    """Name of one of our parameters in pi0's PyTorch state dict (see ``PI0_PARAMETER_PREFIXES``)."""
    for ours, theirs in PI0_PARAMETER_PREFIXES.items():
        if name.startswith(ours):
            return theirs + name[len(ours) :]
    return name


class Reasoning(NamedTuple):
    """Decoded reasoning: ``tokens`` (B, L) (``pad_id`` after the end), ``lengths`` (B,) tokens before
    [EOS] (or all generated ones when no [EOS] came)."""

    tokens: Tensor
    lengths: Tensor


def _require(td: TensorDictBase, key: str, owner: str) -> Tensor:
    if key not in td.keys(include_nested=True):
        raise KeyError(
            f"{owner} needs key {key!r}; the tensordict has {sorted(map(str, td.keys(True, True)))}"
        )
    return td.get(key)


def _drop_empty_slots(tokens: Tensor, mask: Tensor) -> tuple[Tensor, Tensor]:
    """Object tokens (B, K, W) and their mask (B, K) with each sample's real slots moved to the
    front in their order, cut to the batch's most real slots. Empty slots are masked keys and, with
    packed positions, take no position, so every real token's output is what it was: the batch just
    stops paying for the catalogue's unused slots (on Hotpot 2 of 12 rows per frame)."""
    n = int(mask.sum(1).max())
    if n == mask.shape[1]:
        return tokens, mask
    order = torch.sort((~mask).to(torch.uint8), dim=1, stable=True).indices[:, :n]
    return tokens.gather(1, order[..., None].expand(-1, -1, tokens.shape[-1])), mask.gather(1, order)


def _last_true(mask: Tensor) -> Tensor:
    """Index of the last True per row.  (B, L) -> (B,)"""
    idx = torch.arange(mask.shape[1], device=mask.device)
    return (mask.long() * (idx + 1)).argmax(dim=1)


def sample_from_logits(
    logits: Tensor, temperature: float = 0.0, top_p: float = 1.0, generator: torch.Generator | None = None
) -> Tensor:
    """Greedy (``temperature == 0``) or temperature / nucleus sampling.  (B, V) -> (B,)"""
    if temperature <= 0.0:
        return logits.argmax(dim=-1)
    probs = torch.softmax(logits.float() / temperature, dim=-1)
    if top_p < 1.0:
        sorted_p, order = probs.sort(dim=-1, descending=True)
        drop = sorted_p.cumsum(-1) - sorted_p > top_p  # keep the smallest set reaching top_p
        sorted_p = sorted_p.masked_fill(drop, 0.0)
        probs = torch.zeros_like(probs).scatter(-1, order, sorted_p)
    return _multinomial(probs, generator)


def _multinomial(probs: Tensor, generator: torch.Generator | None) -> Tensor:
    """One draw per row, on the generator's device when it has one.  (B, V) -> (B,)"""
    if generator is not None and generator.device != probs.device:
        return (
            torch.multinomial(probs.to(generator.device), 1, generator=generator).squeeze(-1).to(probs.device)
        )
    return torch.multinomial(probs, 1, generator=generator).squeeze(-1)


class OneTwoVLA(nn.Module):
    """OneTwoVLA on pi0's architecture (paper Sec. 3.1). See the module docstring for the layout."""

    def __init__(self, config: OneTwoVLAConfig) -> None:
        super().__init__()
        self.config = config
        b = config.backbone
        self.backbone = GemmaModel(b, config.vocab_size)
        self.lm_head = nn.Linear(b.width, config.vocab_size, bias=False)
        self.expert = GemmaModel(config.expert, None)
        self.flow = FlowMatchingHead(config)
        if config.uses_pixels:
            self.vision = build_vision_encoder(config.vision, config.image_size, b.width)
            self.vision_projector = nn.Linear(self.vision.out_dim, b.width)
        if config.uses_objects:
            self.objects = ObjectEncoder(
                config.object_dim,
                config.num_object_categories,
                b.width,
                config.reference_blank_columns,
                config.category_tokens,
                config.object_category_norm,
                config.object_near_columns,
                config.object_near_scales,
                config.mention_tokens,
                config.line_break_tokens,
            )
        if config.state_token:
            self.state_token = nn.Linear(config.state_dim, b.width)
        if config.decision_state:
            d_state = config.state_dim * (config.state_history if config.decision_history else 1)
            self.decision_state = nn.Sequential(
                nn.Linear(b.width + d_state, b.width), nn.GELU(), nn.Linear(b.width, b.width)
            )
        self.register_buffer("state_mean", torch.zeros(config.state_dim))
        self.register_buffer("state_std", torch.ones(config.state_dim))
        self.register_buffer("action_mean", torch.zeros(config.action_dim))
        self.register_buffer("action_std", torch.ones(config.action_dim))
        self._init_weights()
        if config.tie_word_embeddings:
            self.lm_head.weight = self.backbone.embed_tokens.weight

    def _init_weights(self) -> None:
        for model in (self.backbone, self.expert):
            for m in model.modules():
                if isinstance(m, nn.Linear):
                    nn.init.normal_(m.weight, std=0.02)
                elif isinstance(m, nn.Embedding):
                    nn.init.normal_(m.weight, std=0.02)
        nn.init.normal_(self.lm_head.weight, std=0.02)
        if self.config.decision_state:  # starts as the decision without s_t
            nn.init.zeros_(self.decision_state[-1].weight)
            nn.init.zeros_(self.decision_state[-1].bias)

    # ------------------------------------------------------------------ normalisation
    @torch.no_grad()
    def set_normalization(self, stats: Mapping[str, Mapping[str, Any]]) -> None:
        """Set mean/std of proprio and actions: ``{keys.STATE: {"mean", "std"}, keys.ACTION: {...}}``.

        Values are per-dimension (D_s,) / (D_a,) array-likes (LeRobot dataset-stats layout); extra
        fields (min, max, q01...) are ignored. A std below ``CONSTANT_STD`` marks a constant
        dimension (e.g. rotation deltas of an expert that never turns the gripper). For proprio it
        becomes 1 (shift only), so an input that leaves its training value stays bounded. For
        actions it becomes ``CONSTANT_STD``: the normalised training target of such a dimension is
        0, and un-normalising maps whatever the flow sampler leaves there (normalised units, noise
        of scale 1; Sec. "Framework of OneTwoVLA", pi0's flow matching) back to the training value
        instead of executing it as a raw command (a residual of 0.05 would become a 0.05 rad turn
        per step).
        Optional ``keys.OBJECTS`` stats (per feature column, ``object_dim - OBJ_FEATURES`` values,
        over visible rows) standardise the object-token features (``ObjectEncoder``).
        They are buffers, so they are saved with the weights. Batches carry raw values.
        """
        if keys.OBJECTS in stats and self.config.uses_objects:
            obj = stats[keys.OBJECTS]
            for field in ("mean", "std"):
                if field not in obj:
                    raise KeyError(f"normalisation stats for {keys.OBJECTS!r} lack {field!r}")
            self.objects.set_normalization(obj["mean"], obj["std"])
            if self.config.object_category_norm:
                for field in ("category_ids", "category_mean", "category_std"):
                    if field not in obj:
                        raise KeyError(
                            f"object_category_norm: normalisation stats for {keys.OBJECTS!r} lack {field!r} "
                            "(TrainingSampler.stats() gives them)"
                        )
                self.objects.set_category_normalization(
                    obj["category_ids"], obj["category_mean"], obj["category_std"]
                )
        for key, prefix, dim in (
            (keys.STATE, "state", self.config.state_dim),
            (keys.ACTION, "action", self.config.action_dim),
        ):
            if key not in stats:
                continue
            for field in ("mean", "std"):
                if field not in stats[key]:
                    raise KeyError(f"normalisation stats for {key!r} lack {field!r}")
                value = torch.as_tensor(stats[key][field], dtype=torch.float32).reshape(-1)
                if value.numel() != dim:
                    raise ValueError(
                        f"normalisation {key}.{field} has {value.numel()} values, expected {dim}"
                    )
                if field == "std" and bool((value < 0).any()):
                    raise ValueError(f"normalisation {key}.std must be >= 0")
                if field == "std":
                    fill = 1.0 if key == keys.STATE else CONSTANT_STD
                    value = torch.where(value < CONSTANT_STD, torch.full_like(value, fill), value)
                getattr(self, f"{prefix}_{field}").copy_(value)

    def normalize_state(self, state: Tensor) -> Tensor:
        return (state - self.state_mean) / self.state_std

    def normalize_action(self, action: Tensor) -> Tensor:
        return (action - self.action_mean) / self.action_std

    def unnormalize_action(self, action: Tensor) -> Tensor:
        return action * self.action_std + self.action_mean

    # ------------------------------------------------------------------ prefix embedding
    def _check_state(self, state: Tensor) -> Tensor:
        c = self.config
        if state.ndim != 3 or tuple(state.shape[1:]) != (c.state_history, c.state_dim):
            raise ValueError(
                f"{keys.STATE}: expected shape (B, {c.state_history}, {c.state_dim}), "
                f"got {tuple(state.shape)}"
            )
        return state.float()

    def _images(self, td: TensorDictBase, key: str, owner: str) -> Tensor:
        c = self.config
        img = _require(td, key, owner)
        expected = (c.num_cameras, 3, c.image_size, c.image_size)
        if img.ndim != 5 or tuple(img.shape[1:]) != expected:
            raise ValueError(
                f"{key}: expected shape (B, {', '.join(map(str, expected))}), got {tuple(img.shape)}"
            )
        if img.dtype == torch.uint8:
            return img.float() / 127.5 - 1.0
        return img.float() * 2.0 - 1.0  # float images in [0, 1]

    def embed_prefix(self, td: TensorDictBase, owner: str = "OneTwoVLA") -> tuple[Tensor, Tensor, Tensor]:
        """Observation tokens + prefix text.  -> embeds (B, L, W), pad mask (B, L), last-text index (B,)"""
        c = self.config
        tokens = _require(td, keys.PREFIX_TOKENS, owner)
        tmask = _require(td, keys.PREFIX_MASK, owner).bool()
        if tokens.shape != tmask.shape:
            raise ValueError(
                f"{keys.PREFIX_TOKENS} {tuple(tokens.shape)} and {keys.PREFIX_MASK} "
                f"{tuple(tmask.shape)} differ in shape"
            )
        if tokens.shape[1] > c.max_prefix_len:
            raise ValueError(
                f"{keys.PREFIX_TOKENS}: length {tokens.shape[1]} > max_prefix_len {c.max_prefix_len}"
            )
        if not bool(tmask.any(dim=1).all()):
            raise ValueError(f"{keys.PREFIX_MASK}: every sample needs at least one real prefix token ([EOP])")
        if bool(((tokens < 0) | (tokens >= c.vocab_size)).any()):
            raise ValueError(f"{keys.PREFIX_TOKENS}: ids must lie in [0, vocab_size={c.vocab_size})")
        B = tokens.shape[0]
        parts, masks = [], []
        frames = [(0, keys.IMAGES, keys.OBJECTS)]
        if c.use_reference:
            frames.append((1, keys.REF_IMAGES, keys.REF_OBJECTS))
        if c.uses_pixels:
            cond = None
            if c.vision.kind == "cnn" and c.vision.film:
                emb = self.backbone.embed_tokens(tokens)  # (B, L_p, W), unscaled
                w = tmask.float()[..., None]
                cond = (emb * w).sum(1) / w.sum(1).clamp_min(1.0)  # pooled prefix text (B, W)
                cond = cond.repeat_interleave(c.num_cameras, dim=0)
            for _, img_key, _ in frames:
                img = self._images(td, img_key, owner).flatten(0, 1)  # (B*C, 3, S, S)
                feats = self.vision_projector(self.vision(img, cond))  # (B*C, T, W)
                feats = feats.reshape(B, -1, feats.shape[-1])  # (B, C*T, W)
                parts.append(feats)
                masks.append(torch.ones(feats.shape[:2], dtype=torch.bool, device=feats.device))
        if c.uses_objects:
            names = self.objects.name_embeddings(self.backbone.embed) if self.objects.named else None
            mentions = self.objects.mention_codes(tokens, tmask) if self.objects.mentions else None
            for frame, _, obj_key in frames:
                rows = _require(td, obj_key, owner).float()
                if rows.ndim != 3 or rows.shape[1] != c.max_objects:
                    raise ValueError(
                        f"{obj_key}: expected shape (B, {c.max_objects}, {c.object_dim}), "
                        f"got {tuple(rows.shape)}"
                    )
                tok, m = self.objects(rows, frame, obj_key, name_embed=names, mentions=mentions)
                if c.drop_empty_slots and c.positions == "packed":  # "slots" keeps every slot's position
                    tok, m = _drop_empty_slots(tok, m)
                parts.append(tok)
                masks.append(m)
        if c.state_token:
            state, real = self._current_state(td, owner)
            parts.append(self.state_token(state)[:, None])
            masks.append(real[:, None])
        parts.append(self.backbone.embed(tokens))
        masks.append(tmask)
        n_obs = sum(p.shape[1] for p in parts[:-1])
        return torch.cat(parts, dim=1), torch.cat(masks, dim=1), n_obs + _last_true(tmask)

    def _current_state(self, td: TensorDictBase, owner: str, history: bool = False) -> tuple[Tensor, Tensor]:
        """Normalised s_t (B, D_s), or with ``history`` every proprio frame, oldest first
        (B, T_s * D_s), and whether each sample has proprio (B,) (``STATE_IS_PAD`` unset)."""
        state = self.normalize_state(self._check_state(_require(td, keys.STATE, owner)))
        state = state.flatten(1) if history else state[:, -1]
        if keys.STATE_IS_PAD in td.keys():
            return state, ~td.get(keys.STATE_IS_PAD).bool().reshape(-1)
        return state, torch.ones(state.shape[0], dtype=torch.bool, device=state.device)

    def decision_feature(self, hidden: Tensor, td: TensorDictBase, owner: str = "OneTwoVLA") -> Tensor:
        """The feature the decision is read from: the final hidden at [EOP] (B, W), plus, with
        ``config.decision_state``, the decision-only term of s_t, or of the whole proprio history
        with ``config.decision_history`` (zero for samples whose ``STATE_IS_PAD`` is set). Nothing
        else reads it, so the proprio reaches the decision alone."""
        if not self.config.decision_state:
            return hidden
        state, real = self._current_state(td, owner, history=self.config.decision_history)
        delta = self.decision_state(torch.cat([hidden, state.to(hidden.dtype)], dim=-1))
        return hidden + delta * real[:, None].to(delta.dtype)

    def positions(self, pad: Tensor) -> tuple[Tensor, Tensor]:
        """Rotary positions of the prefix tokens (B, L) and of the first suffix token (B,), for the
        prefix key mask ``pad`` (B, L) (see ``OneTwoVLAConfig.positions``)."""
        if self.config.positions == "slots":
            B, L = pad.shape
            c = self.config
            pos = torch.arange(L, device=pad.device).expand(B, L)
            start = torch.full((B,), c.num_obs_tokens + c.max_prefix_len, dtype=torch.long, device=pad.device)
            return pos, start
        return (pad.long().cumsum(1) - 1).clamp_min(0), pad.sum(1)

    # ------------------------------------------------------------------ joint (uncached) forward
    def _joint(
        self,
        prefix_embeds: Tensor,
        prefix_pad: Tensor,
        suffix_tokens: Tensor | None = None,
        suffix_mask: Tensor | None = None,
        expert_embeds: Tensor | None = None,
        prefix_rows: Tensor | None = None,
        expert_copies: int = 1,
    ) -> tuple[Tensor, Tensor | None, Tensor | None]:
        """One pass over prefix (+ suffix text) (+ state/action tokens) with the joint mask.

        With ``prefix_rows`` (B, K) the prefix output holds only those rows (B, K, W): the last
        layer then skips the queries, output projection and MLP of every other prefix token.
        ``expert_embeds`` may hold ``expert_copies`` action-expert blocks one after another (several
        flow draws of one prefix): each sees the prefix and itself, at the same positions."""
        B, Np = prefix_pad.shape
        dev = prefix_pad.device
        Ns = 0 if suffix_tokens is None else suffix_tokens.shape[1]
        Ne = 0 if expert_embeds is None else expert_embeds.shape[1]
        prefix_pos, start = self.positions(prefix_pad)
        start = start[:, None]  # (B, 1) position of the first suffix token
        total = Np + Ns + Ne
        mask = torch.zeros(B, total, total, dtype=torch.bool, device=dev)
        mask[:, :, :Np] = prefix_pad[:, None, :]  # every token sees the real prefix tokens
        if Ns:
            causal = torch.ones(Ns, Ns, dtype=torch.bool, device=dev).tril()
            mask[:, Np : Np + Ns, Np : Np + Ns] = causal[None] & suffix_mask.bool()[:, None, :]
        if Ne:
            mask[:, Np + Ns :, Np + Ns :] = self.flow.block_mask(B, dev, copies=expert_copies)
        mask |= torch.eye(total, dtype=torch.bool, device=dev)[None]
        hidden = [prefix_embeds]
        pos = [prefix_pos]
        if Ns:
            hidden[0] = torch.cat([prefix_embeds, self.backbone.embed(suffix_tokens)], dim=1)
            pos[0] = torch.cat([prefix_pos, start + torch.arange(Ns, device=dev)[None]], dim=1)
        hidden.append(expert_embeds)
        expert_pos = torch.arange(Ne // expert_copies, device=dev).repeat(expert_copies)
        pos.append(start + expert_pos[None] if Ne else None)
        last_rows = None
        if prefix_rows is not None:
            kept = prefix_rows
            if Ns:
                kept = torch.cat([prefix_rows, Np + torch.arange(Ns, device=dev)[None].expand(B, -1)], 1)
            last_rows = [kept, None]
            Np = prefix_rows.shape[1]
        out_b, out_e = mixture_forward([self.backbone, self.expert], hidden, pos, mask, last_rows=last_rows)
        return out_b[:, :Np], (out_b[:, Np:] if Ns else None), out_e

    # ------------------------------------------------------------------ inference API
    @torch.no_grad()
    def encode_prefix(self, td: TensorDictBase) -> PrefixCache:
        """Encode observations + prefix text once (Algorithm 1) and return the KV cache (no autograd)."""
        embeds, pad, last = self.embed_prefix(td)
        B, L = pad.shape
        mask = (pad[:, None, :] & pad[:, :, None]) | torch.eye(L, dtype=torch.bool, device=pad.device)[None]
        pos, start = self.positions(pad)
        rec = RecordKV()
        (out,) = mixture_forward([self.backbone.fused()], [embeds], [pos], attention_bias(mask), rec)
        hidden = self.decision_feature(out[torch.arange(B, device=out.device), last], td)
        return PrefixCache(
            k=torch.stack(rec.k, dim=1),
            v=torch.stack(rec.v, dim=1),
            mask=pad,
            next_pos=start,
            hidden=hidden,
            embeds=embeds,
        )

    def decision_weight(self) -> Tensor:
        """LM-head rows of ``[BOA]`` and ``[BOR]`` (2, W): index 0 = ``keys.BOA``, 1 = ``keys.BOR``."""
        ids = torch.tensor([self.config.boa_id, self.config.bor_id], device=self.lm_head.weight.device)
        return self.lm_head.weight[ids]

    def decision_logits(self, cache: PrefixCache) -> Tensor:
        """Language-head logits at [EOP] restricted to ``[BOA]``, ``[BOR]``.  -> (B, 2)"""
        return F.linear(cache.hidden, self.decision_weight())

    @torch.no_grad()
    def generate_reasoning(
        self,
        cache: PrefixCache,
        max_new_tokens: int = 256,
        temperature: float = 0.0,
        top_p: float = 1.0,
        generator: torch.Generator | None = None,
        stop_at_eos: bool = True,
        use_cache: bool = True,
    ) -> Reasoning:
        """Feed ``[BOR]`` after the prefix and decode until ``[EOS]`` or ``max_new_tokens``.

        With ``use_cache`` every step runs one token against the growing cache; without it every
        step recomputes the transformer over prefix + everything decoded so far (reference path).
        """
        c = self.config
        if max_new_tokens <= 0:
            raise ValueError(f"max_new_tokens must be positive, got {max_new_tokens}")
        B, dev = cache.batch_size, cache.k.device
        out = torch.full((B, max_new_tokens), c.pad_id, dtype=torch.long, device=dev)
        lengths = torch.zeros(B, dtype=torch.long, device=dev)
        finished = torch.zeros(B, dtype=torch.bool, device=dev)
        cur = torch.full((B,), c.bor_id, dtype=torch.long, device=dev)
        fed = cur[:, None]
        kv = GrowingKV(cache, max_new_tokens) if use_cache else None
        backbone = self.backbone.fused()
        for step in range(max_new_tokens):
            if use_cache:
                pos = (cache.next_pos + step)[:, None]
                mask = attention_bias(kv.key_mask(1)[:, None, :])  # (B, 1, L + step + 1)
                (h,) = mixture_forward([backbone], [self.backbone.embed(cur[:, None])], [pos], mask, kv)
                kv.advance()
                h = h[:, -1]
            else:
                _, suffix_out, _ = self._joint(
                    cache.embeds, cache.mask, fed, torch.ones_like(fed, dtype=torch.bool)
                )
                h = suffix_out[:, -1]
            nxt = sample_from_logits(self.lm_head(h), temperature, top_p, generator)
            if stop_at_eos:
                is_eos = nxt == c.eos_id
                write = ~finished & ~is_eos
                finished |= is_eos
            else:
                write = torch.ones_like(finished)
            out[:, step] = torch.where(write, nxt, torch.full_like(nxt, c.pad_id))
            lengths += write.long()
            if bool(finished.all()):
                break
            cur = nxt
            if not use_cache:
                fed = torch.cat([fed, nxt[:, None]], dim=1)
        return Reasoning(out[:, : int(lengths.max())], lengths)

    @torch.no_grad()
    def sample_actions(
        self,
        cache: PrefixCache,
        state: Tensor,
        num_steps: int | None = None,
        noise: Tensor | None = None,
        use_cache: bool = True,
        generator: torch.Generator | None = None,
        noise_scale: float | Tensor = 1.0,
    ) -> Tensor:
        """Euler-integrate the flow from noise to an action chunk.  state (B, T_s, D_s) raw ->
        actions (B, H_a, D_a) raw. Every step reuses the prefix cache (``use_cache``) or recomputes
        prefix and action tokens jointly (reference path). Drawn noise is multiplied by
        ``noise_scale``, a number or one per row (0: the flow from zero noise, one deterministic
        chunk)."""
        c = self.config
        num_steps = c.num_flow_steps if num_steps is None else num_steps
        state_n = self.normalize_state(self._check_state(state))
        B, dev = state.shape[0], state.device
        if B != cache.batch_size:
            raise ValueError(f"state batch {B} != cache batch {cache.batch_size}")
        shape = (B, c.action_horizon, c.action_dim)
        if noise is None:
            noise_dev = generator.device if generator is not None else dev
            noise = torch.randn(shape, generator=generator, device=noise_dev).to(dev)
            if isinstance(noise_scale, Tensor):
                noise = noise * noise_scale.to(dev, noise.dtype).reshape(B, 1, 1)
            elif noise_scale != 1.0:
                noise = noise_scale * noise
        elif tuple(noise.shape) != shape:
            raise ValueError(f"noise must have shape {shape}, got {tuple(noise.shape)}")
        Ne = self.flow.num_tokens
        if use_cache:  # everything but the noisy actions is the same at every step: built once
            kv = ReadOnlyKV(cache.k, cache.v)
            mask = torch.cat([cache.mask[:, None, :].expand(B, Ne, -1), self.flow.block_mask(B, dev)], dim=2)
            bias = attention_bias(mask)
            pos = cache.next_pos[:, None] + torch.arange(Ne, device=dev)[None]
            tables = rope_cos_sin(pos, self.config.expert.head_dim)
            experts = [self.backbone, self.expert.fused()]  # the backbone has no tokens here
            state_tok = self.flow.state_tokens(state_n)

            def velocity(x: Tensor, t: Tensor) -> Tensor:
                tokens = torch.cat([state_tok, self.flow.action_tokens(x, t)], dim=1)
                _, e = mixture_forward(experts, [None, tokens], [None, tables], bias, kv)
                return self.flow.velocity(e)
        else:

            def velocity(x: Tensor, t: Tensor) -> Tensor:
                _, _, e = self._joint(cache.embeds, cache.mask, expert_embeds=self.flow.embed(state_n, x, t))
                return self.flow.velocity(e)

        return self.unnormalize_action(euler_integrate(velocity, noise.float(), num_steps))

    # ------------------------------------------------------------------ training forward
    def forward(
        self,
        td: TensorDictBase,
        noise: Tensor | None = None,
        time: Tensor | None = None,
        flow_draws: int = 1,
    ) -> TensorDict:
        """One pass over prefix, suffix text and (when the batch has actions) state + noisy actions.

        Returns a TensorDict with ``decision_logits`` (B, 2), ``suffix_hidden`` (B, L_s, W) (final
        hidden of every suffix token; token j is predicted from position j-1) and, with actions,
        ``flow_pred``/``flow_target`` (B, H_a, D_a) in normalised units and ``flow_time`` (B,).

        ``flow_draws`` K > 1 (or ``noise`` (B, K, H_a, D_a) with ``time`` (B, K)) draws K noisy
        chunks per sample and runs them as K action-expert blocks beside one prefix pass, each
        attending to the prefix and to itself only: ``flow_pred``/``flow_target`` are then
        (B, K, H_a, D_a) and ``flow_time`` (B, K). Each block's prediction is the one a pass with
        that block alone gives; the prefix is paid once for K flow-matching targets.
        """
        c = self.config
        owner = "OneTwoVLA.forward"
        embeds, pad, last = self.embed_prefix(td, owner)
        B = pad.shape[0]
        s_tok = _require(td, keys.SUFFIX_TOKENS, owner)
        s_mask = _require(td, keys.SUFFIX_MASK, owner).bool()
        if s_tok.shape[1] > c.max_suffix_len:
            raise ValueError(
                f"{keys.SUFFIX_TOKENS}: length {s_tok.shape[1]} > max_suffix_len {c.max_suffix_len}"
            )
        if bool(((s_tok < 0) | (s_tok >= c.vocab_size)).any()):
            raise ValueError(f"{keys.SUFFIX_TOKENS}: ids must lie in [0, vocab_size={c.vocab_size})")
        expert_embeds = None
        out: dict[str, Tensor] = {}
        if keys.ACTION in td.keys():
            actions = self.normalize_action(td.get(keys.ACTION).float())
            if tuple(actions.shape[1:]) != (c.action_horizon, c.action_dim):
                raise ValueError(
                    f"{keys.ACTION}: expected (B, {c.action_horizon}, {c.action_dim}), "
                    f"got {tuple(actions.shape)}"
                )
            state = self.normalize_state(self._check_state(_require(td, keys.STATE, owner)))
            if noise is not None and noise.ndim == 4:
                flow_draws = noise.shape[1]
            if noise is None or time is None:
                drawn = self.flow.training_draws(actions.shape, actions.device, draws=flow_draws)
                noise = drawn[0] if noise is None else noise
                time = drawn[1] if time is None else time
            single = noise.ndim == 3  # one draw in the (B, H_a, D_a) layout: the outputs keep it
            if single:
                noise, time = noise[:, None], time[:, None]
            if noise.shape[:2] != (B, flow_draws) or time.shape != (B, flow_draws):
                raise ValueError(
                    f"{flow_draws} flow draws per sample need noise (B, {flow_draws}, H_a, D_a) and "
                    f"time (B, {flow_draws}); got {tuple(noise.shape)} and {tuple(time.shape)}"
                )
            t = time[..., None, None]  # (B, K, 1, 1)
            x_t = t * noise + (1.0 - t) * actions[:, None]
            target = noise - actions[:, None]
            state_k = state.repeat_interleave(flow_draws, 0)
            blocks = self.flow.embed(state_k, x_t.flatten(0, 1), time.flatten())
            expert_embeds = blocks.reshape(B, -1, blocks.shape[-1])  # (B, K * (1 + H_a), W_e)
        # only [EOP] and the suffix are read from the backbone: the last layer skips the other rows
        prefix_out, suffix_out, expert_out = self._joint(
            embeds, pad, s_tok, s_mask, expert_embeds, prefix_rows=last[:, None], expert_copies=flow_draws
        )
        hidden = self.decision_feature(prefix_out[:, 0], td, owner)
        out[OUT_DECISION_LOGITS] = F.linear(hidden, self.decision_weight())
        out[OUT_SUFFIX_HIDDEN] = suffix_out
        if expert_out is not None:
            pred = self.flow.velocity(expert_out.reshape(B * flow_draws, -1, expert_out.shape[-1]))
            pred = pred.view(B, flow_draws, *pred.shape[1:])  # (B, K, H_a, D_a)
            for key, value in ((OUT_FLOW_PRED, pred), (OUT_FLOW_TARGET, target), (OUT_FLOW_TIME, time)):
                out[key] = value[:, 0] if single else value
        return TensorDict(out, batch_size=[B])

    # ------------------------------------------------------------------ checkpoints
    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())

    def save_pretrained(self, directory: str | Path, tokenizer: Any | None = None) -> Path:
        """Write ``model.safetensors`` + ``config.json`` (+ ``tokenizer/`` via ``tokenizer.save(dir)``)."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        if tokenizer is not None:
            self._check_tokenizer(tokenizer)
        save_model(self, str(directory / WEIGHTS_NAME))
        payload = {"model_type": "onetwovla", "config": self.config.to_dict()}
        (directory / CONFIG_NAME).write_text(json.dumps(payload, indent=2, sort_keys=True))
        if tokenizer is not None:
            tokenizer.save(directory / TOKENIZER_DIR)
        logger.info("saved OneTwoVLA (%d parameters) to %s", self.num_parameters(), directory)
        return directory

    def _check_tokenizer(self, tokenizer: Any) -> None:
        c = self.config
        checks = {"vocab_size": c.vocab_size, **{f"{n}_id": v for n, v in c.special_ids.items()}}
        for attr, value in checks.items():
            if hasattr(tokenizer, attr) and getattr(tokenizer, attr) != value:
                raise ValueError(
                    f"tokenizer.{attr} = {getattr(tokenizer, attr)} but the model config has {value}"
                )

    @classmethod
    def from_pretrained(cls, directory: str | Path, device: str | torch.device = "cpu") -> OneTwoVLA:
        """Load a directory written by :meth:`save_pretrained` (the tokenizer is loaded separately from
        ``directory / "tokenizer"`` by ``onetwovla.data.tokenizer``)."""
        directory = Path(directory)
        cfg_path, w_path = directory / CONFIG_NAME, directory / WEIGHTS_NAME
        for p in (cfg_path, w_path):
            if not p.is_file():
                raise FileNotFoundError(f"{p} not found: not a OneTwoVLA checkpoint directory")
        payload = json.loads(cfg_path.read_text())
        if payload.get("model_type") != "onetwovla" or "config" not in payload:
            raise ValueError(f"{cfg_path}: not a OneTwoVLA config (model_type {payload.get('model_type')!r})")
        model = cls(OneTwoVLAConfig.from_dict(payload["config"]))
        missing, unexpected = load_model(model, str(w_path), strict=False, device=str(device))
        optional = {"objects.feature_mean", "objects.feature_std"}  # absent from older checkpoints
        if optional & set(missing):
            logger.warning("%s: no object feature normalisation stored; using raw features", w_path)
        missing = [k for k in missing if k not in optional]
        if missing or unexpected:
            raise ValueError(
                f"{w_path}: weights do not match the config (missing {sorted(missing)[:5]}, "
                f"unexpected {sorted(unexpected)[:5]})"
            )
        return model.to(device)
