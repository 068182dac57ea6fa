"""Object-token encoder: one backbone token per object row (the CPU observation path).

Row layout (``onetwovla.data.keys``): column ``OBJ_CATEGORY`` is the catalogue category id as a float
(0 = empty row), ``OBJ_VISIBLE`` is 1.0 when the base camera sees the object, ``OBJ_FEATURES:`` are
continuous features (zero while hidden). A token is ``category_embed[id] + visible_embed[flag] +
feature_proj(features) + frame_embed[current|reference]``; empty rows are padding (masked keys).
"""

from __future__ import annotations

from torch import Tensor, nn

from onetwovla.data import keys


class ObjectEncoder(nn.Module):
    def __init__(self, object_dim: int, num_categories: int, width: int) -> None:
        super().__init__()
        self.num_categories = num_categories
        self.category_embed = nn.Embedding(num_categories + 1, width)
        self.visible_embed = nn.Embedding(2, width)
        self.feature_proj = nn.Linear(object_dim - keys.OBJ_FEATURES, width)
        self.frame_embed = nn.Embedding(2, width)  # 0 = current observation, 1 = reference

    def forward(self, rows: Tensor, frame: int, key: str = keys.OBJECTS) -> tuple[Tensor, Tensor]:
        """(B, K, D_obj) rows -> tokens (B, K, W) and mask (B, K) (True on non-empty rows)."""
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
        feats = rows[..., keys.OBJ_FEATURES :] * visible[..., None]
        tokens = self.category_embed(cat) + self.visible_embed(visible) + self.feature_proj(feats)
        tokens = tokens + self.frame_embed.weight[frame]
        return tokens, cat > 0
