"""Dual-system baseline (paper Sec. 4.1, "Baselines"; after Hi Robot): a slow System Two reasons at
fixed intervals, a System One action model executes its latest atomic command.

Every ``call_every`` control steps (if no answer is in flight) System Two - a reasoning model,
here a OneTwoVLA checkpoint queried in reasoning mode only - is given the instruction, the
interaction text and its previous answer R, and decodes a new R. The answer arrives
``ceil(latency / dt)`` steps later (latency from the :class:`~onetwovla.policy.LatencyModel`);
meanwhile System One - a model trained with the instruction plus the next-step command as its
prefix (``onetwovla.data`` prefix mode ``"next_step"``) - keeps acting on the stale command, with
temporal ensembling as for the other policies. Before the first answer arrives the robot stands
still.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

from onetwovla.data.keys import BOR
from onetwovla.data.prompt import prefix_text
from onetwovla.data.reasoning import ReasoningContent
from onetwovla.policy import layout as L
from onetwovla.policy.adaptive import PolicyConfig, _StatefulPolicy
from onetwovla.policy.backend import ObsBatch
from onetwovla.policy.text import decode_text, write_text


@dataclass(frozen=True)
class DualSystemConfig:
    call_every: int = 20
    """Control steps between System Two calls (1 s at 20 Hz; it is "always reasoning")."""
    min_latency_steps: int = 1
    """An answer arrives no earlier than this many steps after the call."""


def command_prefix(instruction: str, interaction, reasoning_text: str | None) -> str:
    """System One's prefix: the instruction, interaction and the next-step command of R."""
    command = None
    if reasoning_text:
        c = ReasoningContent.parse(reasoning_text, required=()).content
        text = c.next_step or c.free_text
        command = ReasoningContent(next_step=text).render() if text else None
    return prefix_text(instruction, interaction, command)


class DualSystemPolicy(_StatefulPolicy):
    """System Two (``reasoner`` backend) every K steps with latency, System One (``actor`` backend)."""

    def __init__(
        self, reasoner, actor, cfg: PolicyConfig, layout: L.StateLayout, dual: DualSystemConfig | None = None
    ) -> None:
        if not layout.dual_system:
            raise ValueError("DualSystemPolicy needs StateLayout(dual_system=True) for its in-flight answer")
        super().__init__(actor, cfg, layout)
        self.reasoner = reasoner
        self.dual = dual or DualSystemConfig()

    def _step(self, td, st, obs: ObsBatch, hold) -> None:
        cfg, dual = self.cfg, self.dual
        # 1) an answer in flight arrives
        cd = st[L.COUNTDOWN]
        flying = cd > 0
        cd[flying] -= 1
        for i in ((cd == 0) & flying).nonzero().flatten().tolist():
            text = decode_text(st[L.PENDING][i], st[L.PENDING_LEN][i])
            ref = ObsBatch(
                state=obs.state,
                ref_objects=st.get(L.PENDING_REF_OBJECTS),
                ref_images=st.get(L.PENDING_REF_IMAGES),
            )
            self._adopt_reasoning(st, obs, i, text, ref_obs=ref, reset_history=False)
            cd[i] = -1
        # 2) System Two is called at fixed intervals (one call in flight at a time)
        call = (cd < 0) & (~st[L.STARTED] | (st[L.SINCE_CALL] >= dual.call_every))
        if call.any():
            idx = call.nonzero().flatten()
            r_obs = obs.index(idx)
            r_obs.ref_objects = None if obs.ref_objects is None else st[L.REF_OBJECTS][idx]
            r_obs.ref_images = None if obs.ref_images is None else st[L.REF_IMAGES][idx]
            texts_in = [
                prefix_text(self._instruction(td, i), self._lines(st, i), self._context(st, i, self.reasoner))
                for i in idx.tolist()
            ]
            cache, _ = self.reasoner.encode(r_obs, texts_in)
            t0 = time.perf_counter()
            texts, n_out = self.reasoner.reason(cache)
            wall = (time.perf_counter() - t0) / len(texts)
            for j, i in enumerate(idx.tolist()):
                write_text(st[L.PENDING], st[L.PENDING_LEN], i, texts[j])
                if self.layout.use_objects:
                    st[L.PENDING_REF_OBJECTS][i] = obs.objects[i]
                if self.layout.use_images:
                    st[L.PENDING_REF_IMAGES][i] = obs.images[i]
                lat = cfg.latency.reasoning_call(texts[j], n_out[j])
                cd[i] = max(dual.min_latency_steps, math.ceil(lat * cfg.fps))
                st[L.REASONING_WALL][i] += wall
                st[L.NUM_REASONING][i] += 1
                st[L.SINCE_CALL][i] = 0
        st[L.SINCE_CALL] += 1
        # System Two's modelled time counts as it passes, one step per step with a call in flight:
        # a call still running when the episode ends counts up to the end
        st[L.REASONING_TIME][cd > 0] += 1.0 / cfg.fps
        # 3) System One acts on the latest command (stands still until there is one)
        has_cmd = st[L.REASONING_LEN] > 0
        hold |= ~has_cmd
        no_chunk = ~((st[L.CHUNK_AGE] >= 0) & (st[L.CHUNK_AGE] < self.layout.action_horizon)).any(-1)
        need = has_cmd & ~st[L.FINISHED] & ((st[L.SINCE_QUERY] >= cfg.replan_every) | no_chunk)
        if not need.any():
            st[L.DECISION][call] = BOR
            return
        idx = need.nonzero().flatten()
        a_obs = obs.index(idx)
        a_obs.ref_objects = a_obs.objects  # System One's reference is the current frame (as in training)
        a_obs.ref_images = a_obs.images
        texts_in = [
            command_prefix(self._instruction(td, i), self._lines(st, i), self._reasoning_text(st, i))
            for i in idx.tolist()
        ]
        cache, _ = self.backend.encode(a_obs, texts_in)
        self._act(st, obs, idx, cache)
        st[L.DECISION][call] = BOR  # a System Two call is what this step's record shows
