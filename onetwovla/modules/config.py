"""Frozen configurations of the OneTwoVLA model (paper Sec. 3.1, "Model Instantiation").

The model is pi0's layout: a Gemma backbone that reads the prefix and writes text, and a smaller
Gemma action expert whose layers attend jointly with the backbone's. Two named sizes exist:

* :meth:`OneTwoVLAConfig.tiny` - about 1.5 M parameters, reads object tokens, trains on two CPU cores.
* :meth:`OneTwoVLAConfig.pi0` - pi0's real shape (SigLIP so400m/14 at 224 px, Gemma 2B backbone,
  Gemma 300M expert, 257,152-token vocabulary). Build it on the ``meta`` device to inspect it.

>>> cfg = OneTwoVLAConfig.tiny(vocab_size=300)
>>> batch = cfg.fake_batch(2)
>>> batch["prefix.tokens"].shape
torch.Size([2, 16])
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from typing import Any, Literal

import torch

from onetwovla.data import keys
from onetwovla.modules.objects import feature_columns, near_features

ObsMode = Literal["objects", "pixels", "both"]


@dataclass(frozen=True)
class GemmaConfig:
    """Shape of one Gemma transformer (openpi ``gemma.Config``)."""

    width: int
    """Residual-stream width (2048 for Gemma 2B, 1024 for Gemma 300M)."""
    depth: int
    """Number of layers; the backbone and the action expert must have the same depth."""
    mlp_dim: int
    """Hidden width of the gated GELU MLP."""
    num_heads: int
    """Query heads; shared by both experts because their queries are concatenated."""
    num_kv_heads: int
    """Key/value heads (grouped-query attention); ``num_heads`` must be a multiple of it."""
    head_dim: int
    """Width of one attention head; shared by both experts."""

    def __post_init__(self) -> None:
        for name in ("width", "depth", "mlp_dim", "num_heads", "num_kv_heads", "head_dim"):
            if getattr(self, name) <= 0:
                raise ValueError(f"GemmaConfig.{name} must be positive, got {getattr(self, name)}")
        if self.num_heads % self.num_kv_heads:
            raise ValueError(
                f"GemmaConfig.num_heads ({self.num_heads}) must be a multiple of num_kv_heads "
                f"({self.num_kv_heads}): each key/value head serves a whole group of query heads"
            )
        if self.head_dim % 2:
            raise ValueError(f"GemmaConfig.head_dim ({self.head_dim}) must be even for rotary embeddings")


@dataclass(frozen=True)
class VisionConfig:
    """Image encoder: ``"cnn"`` (small convolutional net, CPU default) or ``"siglip"`` (pi0's ViT)."""

    kind: Literal["cnn", "siglip"] = "cnn"
    """Which encoder turns one camera image into tokens."""
    film: bool = False
    """CNN only: modulate every conv block by FiLM from the pooled prefix-text embedding, so the
    instruction steers what the CNN looks at (measured: 35/60 vs 1/30 successes on CPU)."""
    cnn_channels: tuple[int, ...] = (32, 64, 64, 128)
    """CNN only: output channels of the stride-2 conv blocks."""
    grid: int = 4
    """CNN only: the feature map is pooled to ``grid x grid`` tokens per image."""
    patch_size: int = 14
    """SigLIP only: square patch size."""
    width: int = 1152
    """SigLIP only: ViT width (so400m: 1152)."""
    depth: int = 27
    """SigLIP only: ViT depth (so400m: 27)."""
    mlp_dim: int = 4304
    """SigLIP only: ViT MLP width (so400m: 4304)."""
    num_heads: int = 16
    """SigLIP only: ViT heads (so400m: 16)."""

    def __post_init__(self) -> None:
        if self.kind not in ("cnn", "siglip"):
            raise ValueError(f"VisionConfig.kind must be 'cnn' or 'siglip', got {self.kind!r}")
        if self.film and self.kind != "cnn":
            raise ValueError("VisionConfig.film is implemented for the 'cnn' encoder only")
        if self.kind == "cnn" and (not self.cnn_channels or self.grid <= 0):
            raise ValueError("VisionConfig: the cnn encoder needs at least one conv block and grid > 0")
        if self.kind == "siglip" and self.width % self.num_heads:
            raise ValueError(
                f"VisionConfig.width ({self.width}) must be a multiple of num_heads ({self.num_heads})"
            )

    def tokens_per_image(self, image_size: int) -> int:
        if self.kind == "cnn":
            return self.grid * self.grid
        return (image_size // self.patch_size) ** 2


def _tiny_backbone() -> GemmaConfig:
    return GemmaConfig(width=128, depth=4, mlp_dim=512, num_heads=4, num_kv_heads=1, head_dim=32)


def _tiny_expert() -> GemmaConfig:
    return GemmaConfig(width=64, depth=4, mlp_dim=256, num_heads=4, num_kv_heads=1, head_dim=32)


@dataclass(frozen=True)
class OneTwoVLAConfig:
    """Everything needed to build :class:`onetwovla.modules.OneTwoVLA` and a fake input for it."""

    backbone: GemmaConfig = field(default_factory=_tiny_backbone)
    """Vision-language backbone (reads the prefix, writes reasoning text, predicts the decision)."""
    expert: GemmaConfig = field(default_factory=_tiny_expert)
    """Action expert (reads proprio + noisy actions, attends to the backbone layer by layer)."""
    vision: VisionConfig = field(default_factory=VisionConfig)
    """Image encoder, used when ``obs_mode`` is ``"pixels"`` or ``"both"``."""

    obs_mode: ObsMode = "objects"
    """Observation tokens in the prefix: object rows, camera images, or both. Objects are the CPU
    default (scene reasoning is learnable from them on CPU); pixels are the paper's path."""
    positions: str = "packed"
    """Rotary positions. ``"packed"`` (pi0): positions count the real tokens only, so a hidden object
    row or a longer prefix text moves every later token, and the state/action tokens' distance to
    each observation token changes with the prefix content. ``"slots"``: every observation slot and
    text index keeps its own position, and the suffix starts at ``num_obs_tokens + max_prefix_len``
    whatever the prefix holds, so those distances are constant (checkpoints of pi0 expect "packed")."""
    drop_empty_slots: bool = True
    """With ``"packed"`` positions, move each sample's real object rows to the front (in their order)
    and cut the object tokens to the batch's fullest sample: empty slots are masked and take no
    position, so every output is unchanged while the batch stops paying for the catalogue's unused
    slots (on Hotpot 2 of 12 rows per frame: 0.95x OneTwoVLA's training step, 0.94x flat's).
    ``False`` keeps the prefix length the config fixes (static shapes); ``"slots"`` positions
    always keep every slot."""
    context_scene: bool = True
    """Keep the scene description of the reasoning in force in the prefix (the paper's layout).
    ``False``: the prefix carries its plan, history, next step and dialogue fields only; the scene
    description is still generated at each reasoning step (it leads the chain of thought), but the
    decision and the actions read the scene from the observation tokens alone."""
    context_plan: bool = True
    """Keep the plan of the reasoning in force in the prefix (the paper's layout). ``False``: the
    prefix's R holds history, next step and dialogue only (the plan is still generated)."""
    state_token: bool = False
    """Also put the current proprio state s_t in the prefix, as one observation token after the
    observation rows or images (a linear map of the normalised state). pi0 gives the state to the
    action expert only, so the decision and the reasoning read the robot from the cameras, where
    the wrist view shows the gripper; object rows hold no gripper, and without this token the
    decision head cannot see that a grasp closed on nothing. Off by default (pi0's layout, and
    pi0 checkpoints have no such token): in closed loop on Hotpot it did not raise success and it
    lets the decision read a missed strainer grasp as a finished task (docs/results.md)."""
    decision_state: bool = False
    """Give the current proprio state s_t to the decision alone. A two-layer MLP of the [EOP]
    hidden and the normalised s_t is added to the feature that the ``[BOA]``/``[BOR]`` logits
    are read from. Its last layer starts at zero, so a fresh model decides as it would without
    it. Unlike ``state_token``, no prefix token carries s_t, so the reasoning and the prefix do
    not see it: a closed gripper can tell the decision that a grasp missed, but it cannot teach
    the reasoning to call the task finished. The action expert reads s_t either way, as in pi0.
    A sample without proprio (``STATE_IS_PAD``, vision-language data) skips the term. Off by
    default (pi0 has no such head); the ``onetwovla`` method recipe turns it on."""
    decision_history: bool = False
    """With ``decision_state``, the decision-only term reads the whole proprio history
    (``state_history`` frames, the sampler's ``state_offsets``) instead of s_t alone, so the
    decision can tell a still robot from a moving one at the same pose (on Cocktail with the rest
    pose, the gripper standing over a bottle it has just returned and the one descending to the
    same bottle). Without ``decision_state`` there is no such head and it has no effect (so
    ``decision_state=False`` alone turns the head off in a recipe that sets both)."""
    use_reference: bool = True
    """Also encode the reference observation (images/objects of the latest reasoning step, Sec. 3.1)."""
    reference_blank_columns: tuple[int, ...] = ()
    """Object-row columns (indices >= 2, the features) left out of the reference rows: their
    normalised value is set to 0 before encoding. For columns measured from the gripper (the
    env's ``held`` and ``grasp_dx/dy/dz``), which are stale in a snapshot taken before the gripper
    moved and otherwise read like the current row's."""
    object_category_norm: bool = False
    """Object tokens also read their features standardised per category (``ObjectEncoder``'s
    ``category_norm``; the stats come from the training data's visible rows, ``keys.OBJECTS``'s
    ``category_ids`` / ``category_mean`` / ``category_std`` in ``set_normalization``). Off by
    default."""
    object_near_columns: tuple[int, ...] = ()
    """Object-row feature columns measured from the gripper, in metres (the env's
    ``grasp_dx/dy/dz``), that a token also reads through ``tanh(value / s)`` for each scale ``s`` of
    ``object_near_scales`` (``ObjectEncoder``'s near-field features; ``()``: off). Standardised over
    the training data, such a column spreads over the whole table (12-25 cm on TomatoEgg's data,
    9-16 cm within a category), so the one or two centimetres that decide a grasp are a tenth of its
    spread; ``tanh`` at a scale of centimetres resolves them and saturates far away. Raw values, not
    standardised; hidden rows read 0, and a column of ``reference_blank_columns`` reads 0 in the
    reference rows as well."""
    object_near_scales: tuple[float, ...] = ()
    """Scales (m) of ``object_near_columns``' near-field features, each positive (both set, or neither)."""
    category_tokens: tuple[tuple[int, ...], ...] = ()
    """Token ids of each object category's name, category ids 1..``num_object_categories`` in
    order (``()``: off; an empty name embeds to zero). When set, an object token carries the mean
    of its name's token embeddings (the text embedding table, shared with the prefix and the LM
    head) in place of a learned per-category embedding: a row and the words that name it start
    alike and learn together, as a pretrained VLM's image features already align with the words
    for what they show. The tokenizer must encode each name to these ids inside sentences
    (``OneTwoTokenizer.build``'s ``isolate``); the recipes build both with ``object_names=true``."""
    mention_tokens: tuple[tuple[int, ...], ...] = ()
    """Token ids of each object category's name for the mention feature, category ids
    1..``num_object_categories`` in order (``()``: off). When set, an object token also carries a
    learned embedding of where the prefix text names its category: in the instruction line, first
    after it, later after it (``ObjectEncoder.mention_codes``). The reasoning R of a grounding task
    names its target first ("I need to pick up the banana, which ..."), so the actions can follow
    the object the reasoning names whatever its category; the object rows of pi0-style models have
    no such link (not in the paper, off by default; the recipes' ``object_mentions=true``). The
    tokenizer must encode each name to these ids inside sentences (``OneTwoTokenizer.build``'s
    ``isolate``)."""
    line_break_tokens: tuple[int, ...] = ()
    """Token ids that hold a line break: the first one in the prefix ends the instruction line
    (``OneTwoTokenizer.line_break_ids``). Used by ``mention_tokens``."""
    num_cameras: int = 2
    """Cameras per observation, in ``keys.CAMERAS`` order."""
    image_size: int = 64
    """Square image side in pixels."""
    max_objects: int = 8
    """Object rows per observation (K)."""
    object_dim: int = 16
    """Width of one object row: category id, visible flag, then ``object_dim - 2`` features."""
    num_object_categories: int = 32
    """Largest category id; ids run 1..num_object_categories, 0 marks an empty row."""

    state_dim: int = 7
    """Proprio width D_s: ee position (3), ee axis-angle (3), gripper width (1)."""
    state_history: int = 3
    """Proprio rows T_s (paper: s_t and the states 0.05 s and 0.25 s earlier)."""
    action_dim: int = 7
    """Action width D_a: dpos (3), drot (3), gripper target (1)."""
    action_horizon: int = 8
    """Actions per chunk H_a."""
    num_flow_steps: int = 10
    """Euler steps used by :meth:`OneTwoVLA.sample_actions` by default (pi0: 10)."""
    time_beta_alpha: float = 1.5
    """Flow time t ~ Beta(alpha, beta) * time_scale + time_offset (pi0 values)."""
    time_beta_beta: float = 1.0
    time_scale: float = 0.999
    time_offset: float = 0.001
    time_min_period: float = 4e-3
    """Sinusoidal flow-time embedding periods (pi0 values)."""
    time_max_period: float = 4.0

    vocab_size: int = 512
    """Token vocabulary size (must equal the tokenizer's)."""
    pad_id: int = 0
    bos_id: int = 1
    eos_id: int = 2
    eop_id: int = 3
    bor_id: int = 4
    boa_id: int = 5
    max_prefix_len: int = 128
    """Longest prefix text (tokens) the model accepts."""
    max_suffix_len: int = 64
    """Longest suffix (decision + reasoning + [EOS]) in training batches."""
    tie_word_embeddings: bool = True
    """Share the LM head with the token embedding (PaliGemma does)."""

    def __post_init__(self) -> None:
        if self.positions not in ("packed", "slots"):
            raise ValueError(f"positions must be 'packed' or 'slots', got {self.positions!r}")
        if self.obs_mode not in ("objects", "pixels", "both"):
            raise ValueError(f"obs_mode must be 'objects', 'pixels' or 'both', got {self.obs_mode!r}")
        b, e = self.backbone, self.expert
        if b.depth != e.depth:
            raise ValueError(
                f"backbone.depth ({b.depth}) != expert.depth ({e.depth}): the experts attend jointly "
                "layer by layer, so they need the same number of layers"
            )
        for name in ("num_heads", "num_kv_heads", "head_dim"):
            if getattr(b, name) != getattr(e, name):
                raise ValueError(
                    f"backbone.{name} ({getattr(b, name)}) != expert.{name} ({getattr(e, name)}): "
                    "queries, keys and values of both experts are concatenated in one attention"
                )
        positive = (
            "num_cameras",
            "image_size",
            "max_objects",
            "num_object_categories",
            "state_dim",
            "state_history",
            "action_dim",
            "action_horizon",
            "num_flow_steps",
            "vocab_size",
            "max_prefix_len",
            "max_suffix_len",
        )
        for name in positive:
            if getattr(self, name) <= 0:
                raise ValueError(f"OneTwoVLAConfig.{name} must be positive, got {getattr(self, name)}")
        if self.object_dim < keys.OBJ_FEATURES + 1:
            raise ValueError(
                f"object_dim ({self.object_dim}) must be > {keys.OBJ_FEATURES}: a row holds the category, "
                "the visible flag and at least one feature column"
            )
        blank = feature_columns("reference_blank_columns", self.reference_blank_columns, self.object_dim)
        object.__setattr__(self, "reference_blank_columns", blank)
        near, scales = near_features(self.object_near_columns, self.object_near_scales, self.object_dim)
        object.__setattr__(self, "object_near_columns", near)
        object.__setattr__(self, "object_near_scales", scales)
        for name_field in ("category_tokens", "mention_tokens"):
            names = tuple(tuple(int(i) for i in ids) for ids in getattr(self, name_field))
            object.__setattr__(self, name_field, names)
            if not names:
                continue
            if len(names) != self.num_object_categories:
                raise ValueError(
                    f"{name_field} holds {len(names)} names, num_object_categories is "
                    f"{self.num_object_categories} (one name per category id 1..num_object_categories)"
                )
            for cat, ids in enumerate(names, start=1):
                if any(not 0 <= i < self.vocab_size for i in ids):
                    raise ValueError(
                        f"{name_field}[{cat - 1}] (category {cat}): {list(ids)} must be token ids in "
                        f"[0, vocab_size={self.vocab_size})"
                    )
        breaks = tuple(int(i) for i in self.line_break_tokens)
        object.__setattr__(self, "line_break_tokens", breaks)
        if any(not 0 <= i < self.vocab_size for i in breaks):
            raise ValueError(
                f"line_break_tokens {list(breaks)} must be token ids in [0, vocab_size={self.vocab_size})"
            )
        if self.num_cameras > len(keys.CAMERAS):
            raise ValueError(
                f"num_cameras ({self.num_cameras}) > cameras named in keys.CAMERAS {keys.CAMERAS}"
            )
        special = {n: getattr(self, n) for n in ("pad_id", "bos_id", "eos_id", "eop_id", "bor_id", "boa_id")}
        for name, value in special.items():
            if not 0 <= value < self.vocab_size:
                raise ValueError(f"{name} ({value}) must lie in [0, vocab_size={self.vocab_size})")
        if len(set(special.values())) != len(special):
            raise ValueError(f"special token ids must be distinct, got {special}")
        if self.uses_pixels and self.vision.kind == "siglip" and self.image_size % self.vision.patch_size:
            raise ValueError(
                f"image_size ({self.image_size}) must be a multiple of "
                f"vision.patch_size ({self.vision.patch_size})"
            )
        if self.uses_pixels and self.vision.kind == "cnn":
            min_size = 2 ** len(self.vision.cnn_channels)
            if self.image_size < min_size:
                raise ValueError(
                    f"image_size ({self.image_size}) < {min_size}: too small for the CNN's strides"
                )
        if not (
            self.time_scale > 0.0 and self.time_offset >= 0.0 and self.time_scale + self.time_offset <= 1.0
        ):
            raise ValueError(
                "flow times must lie in (0, 1]: need time_scale > 0, offset >= 0, scale+offset <= 1"
            )
        if self.expert.width % 2:
            raise ValueError(
                f"expert.width ({self.expert.width}) must be even for the sinusoidal time embedding"
            )

    # ------------------------------------------------------------------ derived sizes
    @property
    def uses_pixels(self) -> bool:
        return self.obs_mode in ("pixels", "both")

    @property
    def uses_objects(self) -> bool:
        return self.obs_mode in ("objects", "both")

    @property
    def num_obs_tokens(self) -> int:
        """Observation tokens in front of the prefix text."""
        n_frames = 2 if self.use_reference else 1
        n = 0
        if self.uses_pixels:
            n += n_frames * self.num_cameras * self.vision.tokens_per_image(self.image_size)
        if self.uses_objects:
            n += n_frames * self.max_objects
        return n + int(self.state_token)

    @property
    def special_ids(self) -> dict[str, int]:
        return {n: getattr(self, f"{n}_id") for n in ("pad", "bos", "eos", "eop", "bor", "boa")}

    # ------------------------------------------------------------------ named sizes
    @classmethod
    def tiny(cls, **overrides: Any) -> OneTwoVLAConfig:
        """CPU default: object tokens, width-128 4-layer backbone, width-64 expert (~1.5 M params)."""
        return cls(**overrides)

    @classmethod
    def tiny_pixels(cls, film: bool = True, **overrides: Any) -> OneTwoVLAConfig:
        """The tiny model reading two 64 px cameras through the small CNN (FiLM on by default)."""
        overrides.setdefault("obs_mode", "pixels")
        overrides.setdefault("vision", VisionConfig(kind="cnn", film=film))
        return cls(**overrides)

    @classmethod
    def pi0(cls, **overrides: Any) -> OneTwoVLAConfig:
        """pi0's shape: SigLIP so400m/14 at 224 px, Gemma 2B backbone, Gemma 300M action expert.

        The special ids are PaliGemma's (pad 0, eos 1, bos 2) and, as in the public code, three
        reused location tokens for [BOR]/[BOA]/[EOP] (no vocabulary resize); see :meth:`with_tokenizer`.
        """
        params: dict[str, Any] = dict(
            backbone=GemmaConfig(
                width=2048, depth=18, mlp_dim=16384, num_heads=8, num_kv_heads=1, head_dim=256
            ),
            expert=GemmaConfig(width=1024, depth=18, mlp_dim=4096, num_heads=8, num_kv_heads=1, head_dim=256),
            vision=VisionConfig(kind="siglip"),
            obs_mode="pixels",
            image_size=224,
            action_horizon=16,
            vocab_size=257152,
            max_prefix_len=410,
            max_suffix_len=258,
            pad_id=0,
            eos_id=1,
            bos_id=2,
            eop_id=108,
            bor_id=256000,
            boa_id=256001,
        )
        params.update(overrides)
        return cls(**params)

    def with_tokenizer(self, tokenizer: Any) -> OneTwoVLAConfig:
        """This configuration with the vocabulary size and special ids of ``tokenizer`` (an object
        with ``vocab_size`` and ``pad_id``/``bos_id``/``eos_id``/``eop_id``/``bor_id``/``boa_id``)."""
        names = ("vocab_size", "pad_id", "bos_id", "eos_id", "eop_id", "bor_id", "boa_id")
        missing = [n for n in names if not hasattr(tokenizer, n)]
        if missing:
            raise AttributeError(f"tokenizer lacks {missing}")
        return dataclasses.replace(self, **{n: int(getattr(tokenizer, n)) for n in names})

    # ------------------------------------------------------------------ (de)serialisation
    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=True)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> OneTwoVLAConfig:
        data = dict(data)
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"unknown OneTwoVLAConfig fields {sorted(unknown)}")
        for name, sub in (("backbone", GemmaConfig), ("expert", GemmaConfig), ("vision", VisionConfig)):
            if isinstance(data.get(name), dict):
                value = dict(data[name])
                if "cnn_channels" in value:
                    value["cnn_channels"] = tuple(value["cnn_channels"])
                data[name] = sub(**value)
        return cls(**data)

    # ------------------------------------------------------------------ fake inputs
    def inputs_spec(
        self, batch_size: int = 1, prefix_len: int = 16, suffix_len: int = 12
    ) -> dict[str, tuple]:
        """``key -> (shape, dtype)`` of a training batch (keys.py names) for this configuration."""
        B, C, S = batch_size, self.num_cameras, self.image_size
        spec: dict[str, tuple] = {}
        if self.uses_pixels:
            spec[keys.IMAGES] = ((B, C, 3, S, S), torch.uint8)
            if self.use_reference:
                spec[keys.REF_IMAGES] = ((B, C, 3, S, S), torch.uint8)
        if self.uses_objects:
            spec[keys.OBJECTS] = ((B, self.max_objects, self.object_dim), torch.float32)
            if self.use_reference:
                spec[keys.REF_OBJECTS] = ((B, self.max_objects, self.object_dim), torch.float32)
        spec[keys.STATE] = ((B, self.state_history, self.state_dim), torch.float32)
        spec[keys.PREFIX_TOKENS] = ((B, prefix_len), torch.int64)
        spec[keys.PREFIX_MASK] = ((B, prefix_len), torch.bool)
        spec[keys.SUFFIX_TOKENS] = ((B, suffix_len), torch.int64)
        spec[keys.SUFFIX_MASK] = ((B, suffix_len), torch.bool)
        spec[keys.DECISION] = ((B,), torch.int64)
        spec[keys.REASONING_MASK] = ((B, suffix_len), torch.bool)
        spec[keys.ACTION] = ((B, self.action_horizon, self.action_dim), torch.float32)
        spec[keys.ACTION_IS_PAD] = ((B, self.action_horizon), torch.bool)
        spec[keys.ACTION_MASK] = ((B,), torch.bool)
        return spec

    def fake_batch(
        self,
        batch_size: int = 2,
        prefix_len: int = 16,
        suffix_len: int = 12,
        seed: int = 0,
        device: torch.device | str = "cpu",
    ):
        """A random but well-formed training batch (a TensorDict with keys.py keys).

        Even rows are ``[BOR]`` samples with reasoning and no action; odd rows are ``[BOA]`` samples
        with an action chunk. Prefix and suffix lengths vary per row so padding is exercised.
        """
        from tensordict import TensorDict

        if prefix_len < 3 or suffix_len < 3:
            raise ValueError("fake_batch needs prefix_len >= 3 and suffix_len >= 3")
        g = torch.Generator().manual_seed(seed)
        B = batch_size
        spec = self.inputs_spec(B, prefix_len, suffix_len)
        n_special = max(self.special_ids.values()) + 1
        lo = n_special if n_special < self.vocab_size - 1 else 0

        def text(L: int) -> torch.Tensor:
            return torch.randint(lo, self.vocab_size, (B, L), generator=g)

        out: dict[str, torch.Tensor] = {}
        for key in (keys.IMAGES, keys.REF_IMAGES):
            if key in spec:
                out[key] = torch.randint(0, 256, spec[key][0], generator=g, dtype=torch.uint8)
        for key in (keys.OBJECTS, keys.REF_OBJECTS):
            if key in spec:
                K = self.max_objects
                rows = torch.randn(B, K, self.object_dim, generator=g)
                n_obj = torch.randint(1, K + 1, (B,), generator=g)
                present = torch.arange(K)[None] < n_obj[:, None]
                visible = present & (torch.rand(B, K, generator=g) < 0.8)
                rows[..., keys.OBJ_CATEGORY] = torch.randint(
                    1, self.num_object_categories + 1, (B, K), generator=g
                ).float()
                rows[..., keys.OBJ_VISIBLE] = visible.float()
                rows[..., keys.OBJ_FEATURES :] *= visible[..., None]
                rows[~present] = 0.0
                out[key] = rows
        out[keys.STATE] = torch.randn(*spec[keys.STATE][0], generator=g)
        p_len = torch.randint(3, prefix_len + 1, (B,), generator=g)
        p_mask = torch.arange(prefix_len)[None] < p_len[:, None]
        p_tok = text(prefix_len)
        p_tok[:, 0] = self.bos_id
        p_tok[torch.arange(B), p_len - 1] = self.eop_id
        p_tok[~p_mask] = self.pad_id
        is_bor = torch.arange(B) % 2 == 0
        s_len = torch.where(is_bor, torch.randint(3, suffix_len + 1, (B,), generator=g), torch.ones(B).long())
        s_mask = torch.arange(suffix_len)[None] < s_len[:, None]
        s_tok = text(suffix_len)
        s_tok[:, 0] = torch.where(is_bor, self.bor_id, self.boa_id)
        s_tok[is_bor, s_len[is_bor] - 1] = self.eos_id
        s_tok[~s_mask] = self.pad_id
        r_mask = s_mask.clone()
        r_mask[:, 0] = False
        r_mask &= is_bor[:, None]
        out[keys.PREFIX_TOKENS], out[keys.PREFIX_MASK] = p_tok, p_mask
        out[keys.SUFFIX_TOKENS], out[keys.SUFFIX_MASK] = s_tok, s_mask
        out[keys.DECISION] = torch.where(is_bor, keys.BOR, keys.BOA)
        out[keys.REASONING_MASK] = r_mask
        out[keys.ACTION] = torch.randn(*spec[keys.ACTION][0], generator=g)
        n_valid = torch.randint(1, self.action_horizon + 1, (B,), generator=g)
        out[keys.ACTION_IS_PAD] = torch.arange(self.action_horizon)[None] >= n_valid[:, None]
        out[keys.ACTION_MASK] = ~is_bor
        return TensorDict(out, batch_size=[B], device=device)
