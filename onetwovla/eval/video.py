"""MP4 rollouts with the current reasoning and decision drawn under the camera views."""

from __future__ import annotations

import textwrap
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

DECISION_NAMES = {1: "[BOR] reasoning", 0: "[BOA] acting", -1: "executing chunk"}
DECISION_COLOURS = {1: (255, 170, 40), 0: (90, 200, 90), -1: (170, 170, 170)}


def annotate(
    images: Sequence[np.ndarray],
    step: int,
    decision: int,
    reasoning: str,
    utterance: str = "",
    scale: int = 3,
    text_height: int = 170,
) -> np.ndarray:
    """Camera views side by side (each ``(H, W, 3)`` uint8, upscaled) above a text panel."""
    views = [
        np.asarray(Image.fromarray(im).resize((im.shape[1] * scale, im.shape[0] * scale), Image.NEAREST))
        for im in images
    ]
    top = np.concatenate(views, axis=1)
    w = top.shape[1]
    panel = Image.new("RGB", (w, text_height), (20, 20, 20))
    draw = ImageDraw.Draw(panel)
    font = ImageFont.load_default()
    draw.text(
        (4, 2),
        f"t={step:4d}  {DECISION_NAMES.get(decision, str(decision))}",
        fill=DECISION_COLOURS.get(decision, (255, 255, 255)),
        font=font,
    )
    y = 16
    if utterance:
        draw.text((4, y), f"Robot says: {utterance}"[: w // 6], fill=(120, 180, 255), font=font)
        y += 12
    chars = max(20, w // 6)
    for line in (reasoning or "(no reasoning yet)").splitlines():
        for part in textwrap.wrap(line, chars) or [""]:
            if y > text_height - 12:
                break
            draw.text((4, y), part, fill=(230, 230, 230), font=font)
            y += 11
    frame = np.concatenate([top, np.asarray(panel)], axis=0)
    # even sizes for the H.264 encoder
    return frame[: frame.shape[0] // 2 * 2, : frame.shape[1] // 2 * 2]


def write_mp4(path: str | Path, frames: Sequence[np.ndarray], fps: int = 20) -> Path:
    import imageio.v3 as iio

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not frames:
        raise ValueError(f"no frames to write to {path}")
    iio.imwrite(path, np.stack(frames), fps=fps, plugin="pyav", codec="libx264")
    return path
