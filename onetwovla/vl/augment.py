"""Image augmentations of the synthetic vision-language data (paper Sec. 3.3, appendix "Synthetic
Vision-Language Data Examples", Fig. "Augmentations for our synthetic images").

The paper makes its synthetic images look like the robot's wrist fisheye camera by randomly applying
a fisheye distortion or compositing a robot gripper whose brightness is adapted to the image. Both
act on one uint8 image (H, W, 3) and keep its size:

* :func:`fisheye`: barrel distortion; the centre pixel stays, straight lines bend and the corners
  (which map outside the source image) are filled, so the image border moves inward;
* :func:`composite_gripper`: a two-finger gripper silhouette drawn at a requested pixel position,
  its grey level scaled by the mean brightness of the image beneath it.

>>> import numpy as np
>>> img = np.full((64, 64, 3), 200, np.uint8)
>>> fisheye(img, 0.4).shape
(64, 64, 3)
>>> out, mask = composite_gripper(img, center=(32.0, 50.0), width=20.0)
>>> bool(mask[52, 39]), bool(mask[52, 32])  # a finger right of the centre, the gap between them
(True, False)
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

GRIPPER_GREY = 0.55
"""Grey level (0..1) of the gripper before brightness matching (a mid-grey aluminium finger)."""


@functools.lru_cache(maxsize=32)
def _fisheye_map(h: int, w: int, strength: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Source coordinates (float) of every output pixel and the mask of pixels that fall inside."""
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    cx, cy = (w - 1) / 2.0, (h - 1) / 2.0
    u, v = (xs - cx) / cx, (ys - cy) / cy  # [-1, 1]
    r2 = u * u + v * v
    # barrel distortion: an output pixel at radius r shows the source at r * (1 + k r^2), so the
    # periphery is compressed towards the centre and the corners look beyond the source image.
    scale = 1.0 + strength * r2
    sx, sy = u * scale * cx + cx, v * scale * cy + cy
    inside = (sx >= 0) & (sx <= w - 1) & (sy >= 0) & (sy <= h - 1)
    return sx, sy, inside


def fisheye(image: np.ndarray, strength: float = 0.35, fill: int = 0) -> np.ndarray:
    """Barrel (fisheye) distortion of ``image`` (H, W, 3) uint8 with bilinear sampling.

    ``strength`` is the radial coefficient k (0 = identity); pixels whose source lies outside the
    image are set to ``fill`` (the dark vignette of a fisheye lens).
    """
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise ValueError(f"fisheye: expected a uint8 (H, W, 3) image, got {img.dtype} {img.shape}")
    if strength < 0:
        raise ValueError(f"fisheye: strength must be >= 0, got {strength}")
    if strength == 0:
        return img.copy()
    h, w = img.shape[:2]
    sx, sy, inside = _fisheye_map(h, w, float(strength))
    x0 = np.clip(np.floor(sx).astype(np.int64), 0, w - 1)
    y0 = np.clip(np.floor(sy).astype(np.int64), 0, h - 1)
    x1, y1 = np.minimum(x0 + 1, w - 1), np.minimum(y0 + 1, h - 1)
    fx, fy = (sx - x0)[..., None], (sy - y0)[..., None]
    f = img.astype(np.float32)
    top = f[y0, x0] * (1 - fx) + f[y0, x1] * fx
    bot = f[y1, x0] * (1 - fx) + f[y1, x1] * fx
    out = top * (1 - fy) + bot * fy
    out[~inside] = fill
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


@dataclass(frozen=True)
class GripperPose:
    """Where the composited gripper goes: ``center`` (x, y) in pixels is the midpoint between the
    fingertips, ``width`` the distance between the fingers' outer edges in pixels, ``angle`` the
    rotation in radians (0: fingers point up the image, as in a wrist view)."""

    center: tuple[float, float]
    width: float
    angle: float = 0.0
    opening: float = 0.5
    """Gap between the fingers as a fraction of ``width``."""


def gripper_mask(shape: tuple[int, int], pose: GripperPose) -> np.ndarray:
    """(H, W) bool silhouette of a parallel-jaw gripper: two fingers whose tips meet the line
    through ``pose.center``, joined by a palm below them that runs off towards the image border."""
    h, w = shape
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64) + 0.5
    cx, cy = pose.center
    # gripper frame: a along the finger axis (towards the palm = +a), b across the fingers
    ca, sa = np.cos(pose.angle), np.sin(pose.angle)
    dx, dy = xs - cx, ys - cy
    b = dx * ca + dy * sa
    a = -dx * sa + dy * ca
    half = pose.width / 2.0
    finger_w = max(1.0, pose.width * (1.0 - pose.opening) / 2.0)
    gap = half - finger_w
    finger_len = pose.width * 0.9
    fingers = (np.abs(b) >= gap) & (np.abs(b) <= half) & (a >= -0.5 * finger_w) & (a <= finger_len)
    palm = (np.abs(b) <= half * 1.1) & (a > finger_len) & (a <= finger_len + pose.width * 0.6)
    mount = (np.abs(b) <= half * 0.45) & (a > finger_len)
    return fingers | palm | mount


def composite_gripper(
    image: np.ndarray,
    center: tuple[float, float],
    width: float,
    angle: float = 0.0,
    opening: float = 0.5,
    grey: float = GRIPPER_GREY,
) -> tuple[np.ndarray, np.ndarray]:
    """Draw a gripper into ``image`` (H, W, 3) uint8; returns ``(image, mask)``.

    Adaptive brightness (paper appendix, Fig. "Augmentations"): the gripper's grey level is
    ``grey`` times twice the mean luminance of the image (clipped), so it is dark in dark scenes and
    light in bright ones; a slight vertical shading gives it volume. The fingertip midpoint lands
    on ``center`` (x, y in pixels).
    """
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise ValueError(f"composite_gripper: expected a uint8 (H, W, 3) image, got {img.dtype} {img.shape}")
    if width <= 0:
        raise ValueError(f"composite_gripper: width must be > 0, got {width}")
    mask = gripper_mask(img.shape[:2], GripperPose(tuple(center), float(width), float(angle), float(opening)))
    out = img.copy()
    if not mask.any():
        return out, mask
    lum = float(luminance(img).mean()) / 255.0
    level = np.clip(grey * 2.0 * lum, 0.05, 0.95)
    ys = np.nonzero(mask)[0]
    shade = 1.0 - 0.15 * (ys - ys.min()) / max(1, ys.max() - ys.min())
    value = np.clip(level * shade * 255.0, 0, 255)
    out[mask] = np.repeat(value[:, None], 3, axis=1).astype(np.uint8)
    return out, mask


def luminance(image: np.ndarray) -> np.ndarray:
    """(H, W) float Rec. 601 luma of a (H, W, 3) image."""
    f = np.asarray(image, dtype=np.float32)
    return 0.299 * f[..., 0] + 0.587 * f[..., 1] + 0.114 * f[..., 2]


@dataclass(frozen=True)
class AugmentConfig:
    """Which augmentations a synthetic image receives (drawn independently per image)."""

    fisheye_prob: float = 0.3
    """P(fisheye distortion); the paper applies it 'randomly'."""
    fisheye_strength: tuple[float, float] = (0.2, 0.5)
    gripper_prob: float = 0.3
    """P(composited gripper with matched brightness)."""
    gripper_width: tuple[float, float] = (0.25, 0.4)
    """Gripper width as a fraction of the image width."""
    cameras: tuple[str, ...] = ("base",)
    """Cameras whose images are augmented (the wrist render already shows the real fingers)."""

    def __post_init__(self) -> None:
        for name in ("fisheye_prob", "gripper_prob"):
            p = getattr(self, name)
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"AugmentConfig.{name}={p} must be a probability in [0, 1]")


def augment(image: np.ndarray, rng: np.random.Generator, cfg: AugmentConfig) -> tuple[np.ndarray, dict]:
    """Apply the configured random augmentations; returns the image and what was applied.

    Order as in the paper's figure: gripper first, then fisheye (so the gripper bends with the lens).
    """
    out = np.asarray(image)
    applied: dict = {}
    h, w = out.shape[:2]
    if rng.random() < cfg.gripper_prob:
        gw = float(rng.uniform(*cfg.gripper_width)) * w
        center = (float(w / 2 + rng.uniform(-0.1, 0.1) * w), float(h - 0.9 * gw - rng.uniform(0, 0.08) * h))
        out, _ = composite_gripper(out, center, gw, angle=float(rng.uniform(-0.15, 0.15)))
        applied["gripper"] = {"center": center, "width": gw}
    if rng.random() < cfg.fisheye_prob:
        k = float(rng.uniform(*cfg.fisheye_strength))
        out = fisheye(out, k)
        applied["fisheye"] = k
    return out, applied
