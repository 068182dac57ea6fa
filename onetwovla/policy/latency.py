"""How long reasoning and acting take on the robot (paper appendix "Deployment", Table "Computation times").

The simulator does not wait for the model, so the time the robot would stand still while the model
reasons is accounted for by a latency model: a per-call cost for act mode and an affine cost in
the number of generated reasoning tokens for reason mode. The default is fitted to the paper's
measurements on an RTX 4090 with two images (act 0.102 s; reasoning 20/100/200 tokens 0.853 /
2.346 / 4.361 s); :meth:`LatencyModel.fit` takes measured latencies instead (e.g. from this
package's latency benchmark), and policies also record the wall time of each call.

>>> lat = LatencyModel.paper()
>>> round(lat.reasoning(100), 2)
2.4
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path


@dataclass(frozen=True)
class LatencyModel:
    act_s: float = 0.102
    """One act-mode call (prefix encoding, decision, flow sampling)."""
    flat_s: float = 0.082
    """One call of a flat policy (no decision token, instruction-only prefix)."""
    reason_base_s: float = 0.4636
    """Fixed cost of one reason-mode call (prefix encoding, decision)."""
    reason_per_token_s: float = 0.01949
    """Cost of one generated reasoning token."""
    count: str = "words"
    """How a call's length is counted: ``words`` (x ``tokens_per_word``: the length the paper's
    PaliGemma tokenizer would give, so costs stay comparable whatever tokenizer the small model
    uses) or ``tokens`` (the model's own generated tokens)."""
    tokens_per_word: float = 1.3

    def reasoning(self, n_tokens: int) -> float:
        """Seconds for one reasoning call that generated ``n_tokens`` tokens."""
        return self.reason_base_s + self.reason_per_token_s * max(0, int(n_tokens))

    def reasoning_call(self, text: str, n_tokens: int) -> float:
        """Seconds for one reasoning call, counted as ``count`` says."""
        if self.count == "tokens":
            return self.reasoning(n_tokens)
        return self.reasoning(round(len(text.split()) * self.tokens_per_word))

    @classmethod
    def paper(cls) -> LatencyModel:
        return cls()

    @classmethod
    def fit(
        cls, reasoning: Sequence[tuple[int, float]], act_s: float, flat_s: float | None = None
    ) -> LatencyModel:
        """Least-squares fit of ``base + per_token * n`` to measured ``(n_tokens, seconds)`` pairs."""
        if len(reasoning) < 2:
            raise ValueError(f"need at least two (tokens, seconds) measurements, got {len(reasoning)}")
        xs = [float(n) for n, _ in reasoning]
        ys = [float(s) for _, s in reasoning]
        mx, my = sum(xs) / len(xs), sum(ys) / len(ys)
        var = sum((x - mx) ** 2 for x in xs)
        if var == 0:
            raise ValueError("the measurements must cover at least two different token counts")
        slope = sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / var
        return cls(
            act_s=act_s,
            flat_s=act_s if flat_s is None else flat_s,
            reason_base_s=my - slope * mx,
            reason_per_token_s=slope,
            count="tokens",
        )

    def to_json(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(asdict(self), indent=2))

    @classmethod
    def from_json(cls, path: str | Path) -> LatencyModel:
        d = json.loads(Path(path).read_text())
        try:
            return cls(**d)
        except TypeError as e:
            raise ValueError(f"{path}: not a LatencyModel ({e})") from e
