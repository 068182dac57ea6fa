"""Object-token encoder: one backbone token per object row (the CPU observation path).

Row layout (``onetwovla.data.keys``): column ``OBJ_CATEGORY`` is the catalogue category id as a float
(0 = empty row), ``OBJ_VISIBLE`` is 1.0 when the base camera sees the object, ``OBJ_FEATURES:`` are
continuous features (zero while hidden). A token is ``category_embed[id] + visible_embed[flag] +
feature_proj(features) + frame_embed[current|reference]``; empty rows are padding (masked keys).
The features are standardised first with per-column mean/std of the visible rows of the training
data (``set_normalization``; identity until set), as proprio and actions are: raw positions in
metres vary by a few centimetres between scenes, too little signal for a linear projection to
read at grasping precision within a short training run.

With ``category_norm`` (``OneTwoVLAConfig.object_category_norm``) a token also carries
``category_proj`` of the features standardised per category (each object's own mean/std over the
visible rows of the training data, ``set_category_normalization``): an object placed within a
few centimetres of one spot (TomatoEgg's bottles) varies by a tenth of a column's spread across
all objects, and by about one of its own.

With ``near_columns`` and ``near_scales`` (``OneTwoVLAConfig.object_near_columns`` /
``object_near_scales``) a token also carries ``near_proj`` of ``tanh(value / s)`` of those raw columns
(metres from the gripper) at each scale ``s``: standardised over the table, the centimetres that
decide a grasp are a tenth of a column's spread; at a scale of centimetres they span the range.

With ``category_tokens`` (``OneTwoVLAConfig.category_tokens``) the category part of a token is the
mean of the category name's token embeddings, passed in by the model from its text embedding table
(``forward(..., name_embed=...)``), instead of ``category_embed[id]``.

With ``mention_tokens`` (``OneTwoVLAConfig.mention_tokens``) a token also carries
``mention_embed[code]``: where the prefix text names the object's category (:meth:`mention_codes`).
The code tells apart a name in the instruction line, the first name after it (the reasoning R and
the interaction turns: "I need to pick up the banana, which ...") and a later one, so an action
that follows the reasoning's first-named object does not depend on having seen that category in
the robot data.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from torch import Tensor, nn

from onetwovla.data import keys


def feature_columns(name: str, columns: Sequence[int], object_dim: int) -> tuple[int, ...]:
    """``columns`` as ints, each an object-row feature column (``keys.OBJ_FEATURES`` <= c <
    ``object_dim``); a ValueError naming ``name`` otherwise."""
    cols = tuple(int(i) for i in columns)
    bad = [i for i in cols if not keys.OBJ_FEATURES <= i < object_dim]
    if bad:
        raise ValueError(
            f"{name} {bad} must be feature columns in [{keys.OBJ_FEATURES}, object_dim={object_dim})"
        )
    return cols


def near_features(
    columns: Sequence[int], scales: Sequence[float], object_dim: int
) -> tuple[tuple[int, ...], tuple[float, ...]]:
    """The near-field columns and scales (``OneTwoVLAConfig.object_near_columns`` /
    ``object_near_scales``), checked: feature columns, and both given with positive scales or
    neither."""
    cols = feature_columns("object_near_columns", columns, object_dim)
    scl = tuple(float(v) for v in scales)
    if bool(cols) != bool(scl) or any(not v > 0 for v in scl):
        raise ValueError(
            f"object_near_columns {list(cols)} and object_near_scales {list(scl)}: set both "
            "(scales positive, in metres) or neither"
        )
    return cols, scl


MENTION_CODES = (
    "unnamed",
    "first after the instruction",
    "later after the instruction",
    "in the instruction",
    "in the instruction, first after it",
    "in the instruction, later after it",
)
"""What ``ObjectEncoder.mention_codes`` returns, by code: 3 * (named in the instruction line) + (0:
not named after it, 1: the first category named after it, 2: named after it, later)."""


def _name_table(num_categories: int, names: Sequence[Sequence[int]]) -> tuple[Tensor, Tensor]:
    """Token ids of each category's name, (C + 1, L) padded, and their mask; row 0 (empty rows) and
    unnamed categories have none."""
    longest = max([1, *(len(ids) for ids in names)])
    table = torch.zeros(num_categories + 1, longest, dtype=torch.long)
    mask = torch.zeros(num_categories + 1, longest, dtype=torch.bool)
    for cat, ids in enumerate(names, start=1):
        table[cat, : len(ids)] = torch.as_tensor(list(ids), dtype=torch.long)
        mask[cat, : len(ids)] = True
    return table, mask


class ObjectEncoder(nn.Module):
    def __init__(
        self,
        object_dim: int,
        num_categories: int,
        width: int,
        reference_blank: tuple[int, ...] = (),
        category_tokens: Sequence[Sequence[int]] = (),
        category_norm: bool = False,
        near_columns: Sequence[int] = (),
        near_scales: Sequence[float] = (),
        mention_tokens: Sequence[Sequence[int]] = (),
        line_break_tokens: Sequence[int] = (),
    ) -> None:
        super().__init__()
        self.num_categories = num_categories
        self.named = bool(category_tokens)
        if self.named:  # one name per category id 1..num_categories (OneTwoVLAConfig checks it)
            table, mask = _name_table(num_categories, category_tokens)
            # not saved: they follow the config; row 0 (empty rows) has no name and embeds to zero
            self.register_buffer("name_tokens", table, persistent=False)
            self.register_buffer("name_mask", mask, persistent=False)
        else:
            self.category_embed = nn.Embedding(num_categories + 1, width)
        self.visible_embed = nn.Embedding(2, width)
        self.feature_proj = nn.Linear(object_dim - keys.OBJ_FEATURES, width)
        self.frame_embed = nn.Embedding(2, width)  # 0 = current observation, 1 = reference
        n = object_dim - keys.OBJ_FEATURES
        self.register_buffer("feature_mean", torch.zeros(n))
        self.register_buffer("feature_std", torch.ones(n))
        self.category_norm = bool(category_norm)
        if self.category_norm:  # saved with the weights; identity until set
            self.register_buffer("category_mean", torch.zeros(num_categories + 1, n))
            self.register_buffer("category_std", torch.ones(num_categories + 1, n))
            self.category_proj = nn.Linear(n, width)
        near_columns, near_scales = near_features(near_columns, near_scales, object_dim)
        near = [c - keys.OBJ_FEATURES for c in near_columns]
        self.near = bool(near)
        if self.near:  # not saved: they follow the config
            self.register_buffer("near_index", torch.tensor(near, dtype=torch.long), persistent=False)
            inv = 1.0 / torch.tensor([float(v) for v in near_scales])
            self.register_buffer("near_inv_scale", inv, persistent=False)
            self.near_proj = nn.Linear(len(near) * len(near_scales), width)
        self.mentions = bool(mention_tokens)
        if self.mentions:  # not saved: they follow the config
            table, mask = _name_table(num_categories, mention_tokens)
            self.register_buffer("mention_names", table, persistent=False)
            self.register_buffer("mention_mask", mask, persistent=False)
            breaks = torch.tensor(sorted({int(i) for i in line_break_tokens}), dtype=torch.long)
            self.register_buffer("line_breaks", breaks, persistent=False)
            self.mention_embed = nn.Embedding(len(MENTION_CODES), width)
        keep = torch.ones(n)
        blank = feature_columns("reference_blank_columns", reference_blank, object_dim)
        keep[[i - keys.OBJ_FEATURES for i in blank]] = 0.0
        # not saved: it follows the config (OneTwoVLAConfig.reference_blank_columns)
        self.register_buffer("reference_keep", keep, persistent=False)

    @torch.no_grad()
    def set_normalization(self, mean, std) -> None:
        """Per-feature-column mean/std (``object_dim - OBJ_FEATURES`` values each); a std below
        1e-6 (a column constant in the data) becomes 1 (shift only)."""
        n = self.feature_mean.numel()
        mean = torch.as_tensor(mean, dtype=torch.float32).reshape(-1)
        std = torch.as_tensor(std, dtype=torch.float32).reshape(-1)
        if mean.numel() != n or std.numel() != n:
            raise ValueError(
                f"object feature normalisation needs {n} values (object_dim - {keys.OBJ_FEATURES}), "
                f"got mean {mean.numel()} / std {std.numel()}"
            )
        if bool((std < 0).any()):
            raise ValueError("object feature std must be >= 0")
        self.feature_mean.copy_(mean)
        self.feature_std.copy_(torch.where(std < 1e-6, torch.ones_like(std), std))

    @torch.no_grad()
    def set_category_normalization(self, ids, mean, std) -> None:
        """Per-category mean/std of the feature columns for the category ``ids`` given (one row of
        ``object_dim - OBJ_FEATURES`` values each); other categories keep theirs (identity until
        set). A std below 1e-6 becomes 1 (shift only)."""
        if not self.category_norm:
            raise RuntimeError("this ObjectEncoder has no category_norm")
        n = self.feature_mean.numel()
        ids = torch.as_tensor(ids, dtype=torch.long).reshape(-1)
        mean = torch.as_tensor(mean, dtype=torch.float32).reshape(len(ids), -1)
        std = torch.as_tensor(std, dtype=torch.float32).reshape(len(ids), -1)
        if mean.shape[1] != n or std.shape[1] != n:
            raise ValueError(f"per-category object normalisation needs {n} values per category")
        if bool(((ids < 0) | (ids > self.num_categories)).any()):
            raise ValueError(f"category ids must lie in [0, {self.num_categories}], got {ids.tolist()}")
        if bool((std < 0).any()):
            raise ValueError("object feature std must be >= 0")
        self.category_mean[ids] = mean
        self.category_std[ids] = torch.where(std < 1e-6, torch.ones_like(std), std)

    def _standardised(self, rows: Tensor, frame: int, mean: Tensor, std: Tensor) -> Tensor:
        """The feature columns of ``rows`` as ``(x - mean) / std``, zero where hidden or empty and
        in the columns blanked in the reference rows (``frame == 1``)."""
        visible = rows[..., keys.OBJ_VISIBLE] > 0.5
        z = (rows[..., keys.OBJ_FEATURES :] - mean) / std * visible[..., None]
        return z * self.reference_keep if frame == 1 else z

    def near_features(self, rows: Tensor, frame: int) -> Tensor:
        """(B, K, D_obj) rows -> (B, K, C * S): ``tanh(value / s)`` of the near columns (C) at each
        scale (S), column-major; 0 where hidden or empty and, in the reference rows (``frame == 1``),
        in the columns blanked there."""
        if not self.near:
            raise RuntimeError("this ObjectEncoder has no near columns")
        visible = (rows[..., keys.OBJ_VISIBLE] > 0.5).to(rows.dtype)[..., None]
        raw = rows[..., keys.OBJ_FEATURES :].index_select(-1, self.near_index) * visible
        if frame == 1:
            raw = raw * self.reference_keep[self.near_index]
        z = torch.tanh(raw[..., :, None] * self.near_inv_scale)  # (B, K, C, S)
        return z.flatten(-2)

    def category_features(self, rows: Tensor, frame: int) -> Tensor:
        """(B, K, D_obj) rows -> (B, K, n) features standardised by their own category's stats."""
        cat = rows[..., keys.OBJ_CATEGORY].round().long().clamp(0, self.num_categories)
        return self._standardised(rows, frame, self.category_mean[cat], self.category_std[cat])

    def mention_codes(self, text: Tensor, text_mask: Tensor) -> Tensor:
        """(B, L) prefix token ids and their mask -> (B, C + 1) codes (``MENTION_CODES``): where each
        category's name occurs as a run of its ids in the real tokens. The instruction line ends at
        the first token holding a line break (``line_break_tokens``); the first category named after
        it is the one whose first occurrence there starts earliest. Row 0 and unnamed categories
        read 0."""
        if not self.mentions:
            raise RuntimeError("this ObjectEncoder has no mention_tokens")
        names, nmask = self.mention_names, self.mention_mask  # (C + 1, N)
        n, big = names.shape[1], text.shape[1]
        ids = torch.where(text_mask.bool(), text, torch.full_like(text, -1))
        windows = nn.functional.pad(ids, (0, n - 1), value=-1).unfold(1, n, 1)  # (B, L, N)
        same = (windows[:, :, None, :] == names[None, None]) | ~nmask[None, None]
        hit = same.all(-1) & nmask.any(-1)[None, None]  # (B, L, C + 1): a name starts at t
        is_break = torch.isin(ids, self.line_breaks)  # all False when there are none
        after = (is_break.long().cumsum(1) - is_break.long()) > 0  # past the first line break
        in_instruction = (hit & ~after[..., None]).any(1)
        pos = torch.arange(big, device=text.device)[None, :, None].expand_as(hit)
        first_at = torch.where(hit & after[..., None], pos, big).amin(1)  # (B, C + 1)
        named_after = first_at < big
        first = named_after & (first_at == first_at.amin(1, keepdim=True))
        later = named_after & ~first
        return 3 * in_instruction.long() + first.long() + 2 * later.long()

    def name_embeddings(self, embed: Callable[[Tensor], Tensor]) -> Tensor:
        """(C + 1, W): each category name's mean token embedding under ``embed`` (token ids -> vectors,
        the model's text embedding); zero for row 0."""
        if not self.named:
            raise RuntimeError("this ObjectEncoder has no category_tokens")
        e = embed(self.name_tokens)  # (C + 1, L, W)
        w = self.name_mask.to(e.dtype)[..., None]
        return (e * w).sum(1) / w.sum(1).clamp_min(1.0)

    def forward(
        self,
        rows: Tensor,
        frame: int,
        key: str = keys.OBJECTS,
        name_embed: Tensor | None = None,
        mentions: Tensor | None = None,
    ) -> tuple[Tensor, Tensor]:
        """(B, K, D_obj) rows -> tokens (B, K, W) and mask (B, K) (True on non-empty rows).
        ``name_embed`` ((C + 1, W), from :meth:`name_embeddings`) is required with ``category_tokens``,
        ``mentions`` ((B, C + 1), from :meth:`mention_codes`) with ``mention_tokens``."""
        if rows.shape[-1] != self.feature_proj.in_features + keys.OBJ_FEATURES:
            raise ValueError(
                f"{key}: rows have width {rows.shape[-1]}, the model expects "
                f"{self.feature_proj.in_features + keys.OBJ_FEATURES} (config.object_dim)"
            )
        cat_f = rows[..., keys.OBJ_CATEGORY]
        cat = cat_f.round().long()
        bad = (cat < 0) | (cat > self.num_categories) | ((cat_f - cat).abs() > 1e-3)
        if bool(bad.any()):
            raise ValueError(
                f"{key}: column {keys.OBJ_CATEGORY} must hold integer category ids in "
                f"[0, {self.num_categories}], got e.g. {cat_f[bad][0].item()}"
            )
        visible = (rows[..., keys.OBJ_VISIBLE] > 0.5).long()
        feats = self._standardised(rows, frame, self.feature_mean, self.feature_std)
        if self.named:
            if name_embed is None:
                raise ValueError("ObjectEncoder with category_tokens needs name_embed (name_embeddings)")
            category = name_embed[cat]
        else:
            category = self.category_embed(cat)
        tokens = category + self.visible_embed(visible) + self.feature_proj(feats)
        if self.category_norm:
            tokens = tokens + self.category_proj(self.category_features(rows, frame))
        if self.near:
            tokens = tokens + self.near_proj(self.near_features(rows, frame))
        if self.mentions:
            if mentions is None:
                raise ValueError("ObjectEncoder with mention_tokens needs mentions (mention_codes)")
            tokens = tokens + self.mention_embed(mentions.gather(1, cat))
        tokens = tokens + self.frame_embed.weight[frame]
        return tokens, cat > 0
