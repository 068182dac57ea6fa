"""Text as fixed-size UTF-8 byte tensors, so it survives batched envs, collectors and replay buffers.

TorchRL collectors drop undeclared string outputs and string state is lost across ``ParallelEnv``
workers; a ``uint8`` tensor of the UTF-8 bytes plus a length is a plain tensor everywhere and
round-trips exactly, independently of any tokenizer.

>>> t, n = encode_text("Dip the beef.", 32)
>>> decode_text(t, n)
'Dip the beef.'
"""

from __future__ import annotations

import torch


def encode_text(text: str, max_bytes: int) -> tuple[torch.Tensor, int]:
    """``(uint8 (max_bytes,), n)``; longer text is cut at a character boundary."""
    raw = str(text).encode("utf-8")
    if len(raw) > max_bytes:
        raw = raw[:max_bytes].decode("utf-8", errors="ignore").encode("utf-8")
    out = torch.zeros(max_bytes, dtype=torch.uint8)
    if raw:
        out[: len(raw)] = torch.frombuffer(bytearray(raw), dtype=torch.uint8)
    return out, len(raw)


def decode_text(t: torch.Tensor, n: int | torch.Tensor) -> str:
    n = int(n)
    if n <= 0:
        return ""
    return bytes(t[:n].to(torch.uint8).tolist()).decode("utf-8", errors="replace")


def write_text(buf: torch.Tensor, lens: torch.Tensor, index, text: str) -> None:
    """Write ``text`` into row ``index`` of a ``(..., L)`` byte buffer and its ``(...)`` lengths."""
    t, n = encode_text(text, buf.shape[-1])
    buf[index] = t
    lens[index] = n
