"""Adaptive inference of OneTwoVLA (paper Algorithm 1, Sec. 3.1) as a TorchRL policy, and the flat baseline.

Per env and control step (20 Hz)::

    read obs; append a new human utterance to the interaction text ("Human: ...")
    if the model must be queried (episode start, every ``replan_every`` steps, no chunk left):
        decision = [BOR] at episode start (forced), else argmax of the decision head,
                   [BOA] when ``max_consecutive_reasoning`` reasoning calls happened in a row
        [BOR]: decode R'; if it parses, R <- R', I_ref <- I_t (and a new robot question is said
               and appended as "Robot: ..."); else keep R, count it, and act at the next query
               (``act_after_unparseable``). The robot stands still this step (Algorithm 1
               advances t without executing an action) and asks again.
        [BOA]: sample an action chunk conditioned on the proprio history; push it to the ensemble
    execute the temporal ensemble of the chunks covering this step (appendix "Deployment")

``method="flat"`` is the pi0-style baseline on the same model class: the prefix is the
instruction alone, no decision token is read, every query acts.

The whole state lives in the tensordict (keys in :mod:`onetwovla.policy.layout`), so one policy
object serves any number of envs, and ``torchrl.collectors.Collector`` carries it.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from onetwovla.data import keys
from onetwovla.data.prompt import context_text, prefix_text, robot_line
from onetwovla.data.reasoning import CORE_FIELDS, ReasoningContent
from onetwovla.policy import ensemble
from onetwovla.policy import layout as L
from onetwovla.policy.backend import ObsBatch, subset_cache
from onetwovla.policy.latency import LatencyModel
from onetwovla.policy.text import decode_text, write_text

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PolicyConfig:
    """Inference settings shared by the OneTwoVLA, flat and dual-system policies."""

    method: str = "onetwovla"
    """``onetwovla`` (Algorithm 1) or ``flat`` (instruction-only prefix, always act)."""
    replan_every: int = 4
    """Control steps between model queries; the paper queries every 0.2 s (4 steps at 20 Hz)."""
    ensemble_k: float = 0.01
    """Exponential weight ``exp(-k i)`` of the i-th oldest overlapping proposal (ACT's default)."""
    max_consecutive_reasoning: int = 3
    """Bound on reasoning calls in a row before an action is forced (prevents reasoning loops)."""
    act_after_unparseable: bool = True
    """The query after an unparseable reasoning acts on the R in force instead of reading the
    decision (counted as a forced action): greedy decoding from the nearly unchanged observation one
    step later tends to write the same text again. ``False``: only ``max_consecutive_reasoning``
    bounds the retries."""
    force_reasoning_at_start: bool = True
    """Algorithm 1 starts with R = none; the authors' server forces reasoning on the first call."""
    state_offsets: tuple[int, ...] = (5, 1, 0)
    """Proprio rows fed to the action expert, in steps before now: 0.25 s, 0.05 s, now (at 20 Hz)."""
    required_fields: tuple[str, ...] = CORE_FIELDS
    """Fields generated reasoning must contain to replace R (grounding tasks: ``()``, free text)."""
    stop_at_repeated_field: bool = True
    """Read generated reasoning up to the first repeated field label: a model that misses its end
    token writes a complete R and starts a second "What I have done:" (seen on Hotpot after a missed
    grasp, where the strict reading rejected the same text 108 times in one episode). Counted in
    ``policy.num_truncated``; ``False`` rejects such text as unparseable."""
    stop_when_finished: bool = True
    """Stand still once R's next step says the task is finished (Algorithm 1's loop condition)."""
    finished_phrases: tuple[str, ...] = (
        "the task is complete",
        "task is complete",
        "task complete",
        "task finished",
        "task is finished",
    )
    fps: float = 20.0
    """Control rate, for converting modelled latencies into steps."""
    hold_for_latency: bool = False
    """Stand still for the modelled reasoning latency (in control steps) instead of a single step."""
    latency: LatencyModel = field(default_factory=LatencyModel)
    """Per-call costs for the reasoning-time accounting."""
    flat_sees_interaction: bool = True
    """Flat baseline: human utterances are appended to its instruction too, as in its training
    samples (``onetwovla.data.supervision``, prefix mode "instruction")."""
    unstick_after: int = 0
    """Steps in place (the end effector within ``unstick_radius`` of where it stopped, the fingers
    within 2 mm) after which each new action chunk is sampled with its flow noise at
    ``unstick_noise`` instead of the backend's scale; 0: never. A deterministic policy (the flow
    from zero noise, greedy decisions) that proposes a hold at a still state sees that state
    again and holds to the end of the episode; the demonstrations stay in place 7 frames at
    most (``onetwovla.eval.episodes.STALL_STEPS``)."""
    unstick_noise: float = 1.0
    unstick_radius: float = L.STAY_M
    gripper_split: float | None = None
    """Gripper command (the action's last column) between open and closed, e.g. half the opening.
    A closed gripper (last step's command at or below this value) stays closed while the chunks
    covering a step disagree about it (some propose it above, some below) instead of taking their
    mean: the mean of an open and a closed proposal half-opens it, and a half-open gripper drops
    what it holds. It opens once every covering chunk proposes it open. Closing is the plain mean,
    as before. ``None``: the plain weighted mean everywhere (ACT)."""

    def __post_init__(self) -> None:
        if self.method not in ("onetwovla", "flat", "dual_system"):
            raise ValueError(
                f"PolicyConfig.method must be onetwovla, flat or dual_system, got {self.method!r}"
            )
        if self.replan_every < 1:
            raise ValueError(f"PolicyConfig.replan_every must be >= 1, got {self.replan_every}")
        if self.max_consecutive_reasoning < 1:
            raise ValueError("PolicyConfig.max_consecutive_reasoning must be >= 1")
        if self.unstick_after < 0 or self.unstick_noise < 0 or self.unstick_radius <= 0:
            raise ValueError(
                "PolicyConfig.unstick_after and unstick_noise must be >= 0 and unstick_radius > 0, got "
                f"{self.unstick_after}, {self.unstick_noise}, {self.unstick_radius}"
            )
        if self.gripper_split is not None and not math.isfinite(self.gripper_split):
            raise ValueError(
                f"PolicyConfig.gripper_split must be a finite width or None, got {self.gripper_split}"
            )
        if (
            sorted(self.state_offsets, reverse=True) != list(self.state_offsets)
            or min(self.state_offsets) != 0
        ):
            raise ValueError(f"state_offsets must be decreasing and end at 0 (now), got {self.state_offsets}")


def is_finished(content: ReasoningContent, phrases: tuple[str, ...]) -> bool:
    nxt = (content.next_step or "").strip().lower().rstrip(".!")
    return any(nxt == p or nxt.startswith(p + " ") for p in phrases)


class _StatefulPolicy(TensorDictModuleBase):
    """Observation handling, interaction text, proprio history and chunk execution for all policies."""

    def __init__(self, backend, cfg: PolicyConfig, layout: L.StateLayout) -> None:
        super().__init__()
        self.backend = backend
        self.cfg = cfg
        self.layout = layout
        if len(cfg.state_offsets) != backend.state_history:
            raise ValueError(
                f"state_offsets {cfg.state_offsets} has {len(cfg.state_offsets)} rows but the model "
                f"expects state_history={backend.state_history}"
            )
        if layout.history_len < cfg.state_offsets[0] + 1:
            raise ValueError(
                f"layout.history_len ({layout.history_len}) must be > the largest state offset "
                f"({cfg.state_offsets[0]})"
            )
        if (layout.action_horizon, layout.action_dim) != (backend.action_horizon, backend.action_dim):
            raise ValueError(
                f"layout chunk {(layout.action_horizon, layout.action_dim)} != model chunk "
                f"{(backend.action_horizon, backend.action_dim)}"
            )
        if backend.uses_objects and not layout.use_objects or backend.uses_pixels and not layout.use_images:
            raise ValueError(
                "the layout must carry reference objects/images for the model's observation mode"
            )
        obs_keys = [
            L.OBS_PROPRIO,
            L.INSTRUCTION_BYTES,
            L.INSTRUCTION_LEN,
            L.UTTERANCE_BYTES,
            L.UTTERANCE_LEN,
            L.OBS_UTTERANCE_COUNT,
        ]
        if layout.use_objects:
            obs_keys.append(L.OBS_OBJECTS)
        if layout.use_images:
            obs_keys += [f"{cam}_image" for cam in keys.CAMERAS[: layout.num_cameras]]
        self.state_keys = layout.state_keys
        self.in_keys = obs_keys + self.state_keys
        self.out_keys = ["action", *self.state_keys]

    # ------------------------------------------------------------ helpers
    def _obs(self, td: TensorDictBase, st: dict[str, torch.Tensor]) -> ObsBatch:
        state_rows = [self.layout.history_len - 1 - o for o in self.cfg.state_offsets]
        obs = ObsBatch(state=st[L.PROPRIO_HISTORY][:, state_rows])  # (N, T_s, D_s) oldest first
        if self.layout.use_objects:
            obs.objects = td.get(L.OBS_OBJECTS).float()
            obs.ref_objects = st[L.REF_OBJECTS]
        if self.layout.use_images:
            cams = [td.get(f"{cam}_image") for cam in keys.CAMERAS[: self.layout.num_cameras]]
            obs.images = torch.stack([c.permute(0, 3, 1, 2) for c in cams], dim=1).to(
                torch.uint8
            )  # (N,C,3,H,W)
            obs.ref_images = st[L.REF_IMAGES]
        return obs

    def _set_reference(self, st: dict, obs: ObsBatch, idx: torch.Tensor) -> None:
        if self.layout.use_objects:
            st[L.REF_OBJECTS][idx] = obs.objects[idx]
        if self.layout.use_images:
            st[L.REF_IMAGES][idx] = obs.images[idx]

    def _lines(self, st: dict, i: int) -> list[str]:
        n = int(st[L.NUM_INTERACTION][i])
        return [decode_text(st[L.INTERACTION][i, j], st[L.INTERACTION_LEN][i, j]) for j in range(n)]

    def _append_line(self, st: dict, i: int, line: str) -> None:
        n = int(st[L.NUM_INTERACTION][i])
        if n >= self.layout.max_lines:  # keep the newest lines: drop the oldest
            st[L.INTERACTION][i, :-1] = st[L.INTERACTION][i, 1:].clone()
            st[L.INTERACTION_LEN][i, :-1] = st[L.INTERACTION_LEN][i, 1:].clone()
            n = self.layout.max_lines - 1
            log.warning("interaction text exceeds %d lines: dropping the oldest", self.layout.max_lines)
        write_text(st[L.INTERACTION][i], st[L.INTERACTION_LEN][i], n, line)
        st[L.NUM_INTERACTION][i] = n + 1

    def _say(self, st: dict, i: int, text: str) -> None:
        write_text(st[L.UTTERANCE], st[L.UTTERANCE_OUT_LEN], i, text)

    @staticmethod
    def _instruction(td: TensorDictBase, i: int) -> str:
        return decode_text(td.get(L.INSTRUCTION_BYTES)[i], td.get(L.INSTRUCTION_LEN)[i])

    def _hold_action(self, td: TensorDictBase) -> torch.Tensor:
        proprio = td.get(L.OBS_PROPRIO).float()
        a = torch.zeros(proprio.shape[0], self.layout.action_dim)
        a[:, -1] = proprio[:, L.PROPRIO_GRIPPER]  # keep the gripper where it is
        return a

    def _reasoning_text(self, st: dict, i: int) -> str | None:
        n = int(st[L.REASONING_LEN][i])
        return decode_text(st[L.REASONING][i], n) if n > 0 else None

    def _context(self, st: dict, i: int, backend=None):
        """The reasoning in force as ``backend``'s model (default: the policy's) reads it in its
        prefix (``OneTwoVLAConfig.context_scene``, ``context_plan``)."""
        cfg = getattr(backend or self.backend, "cfg", None)
        return context_text(
            self._reasoning_text(st, i),
            getattr(cfg, "context_scene", True),
            getattr(cfg, "context_plan", True),
        )

    def _parse(self, text: str):
        res = ReasoningContent.parse(
            text, required=self.cfg.required_fields, stop_at_repeat=self.cfg.stop_at_repeated_field
        )
        ok = res.ok and not res.content.is_empty
        return res.content, ok, res.truncated

    def _adopt_reasoning(
        self,
        st: dict,
        obs: ObsBatch,
        i: int,
        text: str,
        ref_obs: ObsBatch | None = None,
        reset_history: bool = True,
    ) -> bool:
        """Set R from generated text (Algorithm 1 line 6); returns False (R kept) when it does not parse.

        ``reset_history``: restart the proprio history from the current state, as OneTwoVLA's
        training does after a reasoning step (the robot held still); the dual system keeps acting
        while it reasons and its action model is trained on the full history, so it passes False."""
        content, ok, truncated = self._parse(text)
        if not ok:
            st[L.NUM_UNPARSEABLE][i] += 1
            log.debug("unparseable reasoning kept previous R: %r", text[:200])
            return False
        if truncated:
            st[L.NUM_TRUNCATED][i] += 1
            log.debug("reasoning read up to a repeated field: %r", text[:200])
        prev = self._reasoning_text(st, i)
        prev_q = ReasoningContent.parse(prev, required=()).content.robot_question if prev else None
        write_text(st[L.REASONING], st[L.REASONING_LEN], i, content.render())
        if reset_history:
            # training clamps the proprio history at the reference frame (the robot holds still
            # while it reasons): start the history afresh from the current state
            hist = st[L.PROPRIO_HISTORY]
            hist[i] = hist[i, -1:].expand_as(hist[i])
        if ref_obs is None:
            self._set_reference(st, obs, torch.tensor([i]))
        else:
            if self.layout.use_objects:
                st[L.REF_OBJECTS][i] = ref_obs.ref_objects[i]
            if self.layout.use_images:
                st[L.REF_IMAGES][i] = ref_obs.ref_images[i]
        q = content.robot_question
        if q and q != prev_q:
            self._append_line(st, i, robot_line(q))
            self._say(st, i, q)
        if self.cfg.stop_when_finished and is_finished(content, self.cfg.finished_phrases):
            st[L.FINISHED][i] = True
        return True

    # ------------------------------------------------------------- forward
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        shape = tensordict.batch_size
        td = tensordict.reshape(-1) if len(shape) != 1 else tensordict
        n = td.shape[0]
        st = {k: td.get(k).clone() for k in self.state_keys}
        # per-step outputs start empty
        st[L.DECISION].fill_(L.NO_CALL)
        st[L.UTTERANCE_OUT_LEN].zero_()

        # proprio history: fill at episode start, else shift in the current row
        proprio = td.get(L.OBS_PROPRIO).float()
        fresh = ~st[L.STARTED]
        hist = st[L.PROPRIO_HISTORY]
        hist[~fresh] = torch.cat([hist[~fresh, 1:], proprio[~fresh, None]], dim=1)
        hist[fresh] = proprio[fresh, None].expand(-1, hist.shape[1], -1)
        self._track_place(st, proprio, fresh)

        # human text is appended to the instruction from then on (Sec. 3.1)
        count = _as_count(td.get(L.OBS_UTTERANCE_COUNT), n)
        utt_bytes, utt_len = td.get(L.UTTERANCE_BYTES), td.get(L.UTTERANCE_LEN).reshape(n)
        for i in torch.nonzero(count > st[L.UTTERANCE_SEEN]).flatten().tolist():
            text = decode_text(utt_bytes[i], utt_len[i])
            if text and (self.cfg.method != "flat" or self.cfg.flat_sees_interaction):
                from onetwovla.data.prompt import human_line

                self._append_line(st, i, human_line(text))
            st[L.UTTERANCE_SEEN][i] = count[i]

        obs = self._obs(td, st)
        if self.cfg.method == "flat":  # flat is trained with reference = current frame (supervision)
            self._set_reference(st, obs, torch.arange(n))
            obs = self._obs(td, st)
        elif fresh.any():  # the first reasoning sees the current frame as its reference (as in training)
            self._set_reference(st, obs, fresh.nonzero().flatten())
        hold = torch.zeros(n, dtype=torch.bool)
        self._step(td, st, obs, hold)
        st[L.STARTED][:] = True
        st[L.HOLDING] = hold.clone()  # standing still because of reasoning (for the time accounting)

        # execute: hold still where reasoning happened or the task is finished, else the ensemble
        ens_action, covered = ensemble.current(st[L.CHUNKS], st[L.CHUNK_AGE], self.cfg.ensemble_k)
        hold = hold | st[L.FINISHED] | ~covered
        action = torch.where(hold[:, None], self._hold_action(td), ens_action)
        if self.cfg.gripper_split is not None:
            agree = ensemble.agree(st[L.CHUNKS], st[L.CHUNK_AGE], self.cfg.gripper_split)
            closed = st[L.GRIPPER_COMMAND] <= self.cfg.gripper_split
            keep = closed & ~agree & ~hold & ~fresh
            action[:, -1] = torch.where(keep, st[L.GRIPPER_COMMAND], action[:, -1])
        st[L.GRIPPER_COMMAND] = action[:, -1].clone()
        ensemble.advance(st[L.CHUNK_AGE])
        st[L.SINCE_QUERY] += 1

        for k, v in st.items():
            td.set(k, v)
        td.set("action", action.to(torch.float32))
        if td is not tensordict:
            tensordict.update(td.reshape(shape))
        return tensordict

    def _step(self, td, st, obs, hold) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _track_place(self, st: dict, proprio: torch.Tensor, fresh: torch.Tensor) -> None:
        """Count the steps the robot has stayed in place (``PolicyConfig.unstick_after``)."""
        anchor = st[L.PLACE_ANCHOR]
        stay = ~fresh & L.in_place(proprio, anchor, self.cfg.unstick_radius)
        st[L.IN_PLACE] = torch.where(stay, st[L.IN_PLACE] + 1, torch.zeros_like(st[L.IN_PLACE]))
        anchor[~stay] = proprio[~stay]

    def _act(self, st: dict, obs: ObsBatch, idx: torch.Tensor, cache) -> None:
        chunk = torch.zeros(st[L.CHUNKS].shape[0], self.layout.action_horizon, self.layout.action_dim)
        stuck = (st[L.IN_PLACE][idx] >= self.cfg.unstick_after) if self.cfg.unstick_after else None
        if stuck is not None and bool(stuck.any()):
            scale = torch.full((len(idx),), float(self.backend.noise_scale))
            scale[stuck] = self.cfg.unstick_noise
            chunk[idx] = self.backend.act(cache, obs.state[idx], noise_scale=scale).float()
        else:
            chunk[idx] = self.backend.act(cache, obs.state[idx]).float()
        mask = torch.zeros(st[L.CHUNKS].shape[0], dtype=torch.bool)
        mask[idx] = True
        ensemble.push(st[L.CHUNKS], st[L.CHUNK_AGE], chunk, mask)
        st[L.SINCE_QUERY][idx] = 0
        st[L.NUM_ACT_CALLS][idx] += 1
        st[L.DECISION][idx] = keys.BOA


class OneTwoPolicy(_StatefulPolicy):
    """Algorithm 1 (``method="onetwovla"``) or the flat baseline (``method="flat"``).

    >>> policy = OneTwoPolicy(ModelBackend(model, tok), PolicyConfig(), layout)   # doctest: +SKIP
    >>> td = policy(env.reset())                                                  # doctest: +SKIP
    """

    def _prefix(self, td, st, i: int) -> str:
        instr = self._instruction(td, i)
        if self.cfg.method == "flat":
            return prefix_text(instr, self._lines(st, i) if self.cfg.flat_sees_interaction else ())
        return prefix_text(instr, self._lines(st, i), self._context(st, i))

    def _step(self, td, st, obs, hold) -> None:
        cfg = self.cfg
        n = td.shape[0]
        # standing still while the modelled reasoning latency elapses
        waiting = st[L.HOLD_STEPS] > 0
        st[L.HOLD_STEPS][waiting] -= 1
        hold |= waiting
        no_chunk = ~((st[L.CHUNK_AGE] >= 0) & (st[L.CHUNK_AGE] < self.layout.action_horizon)).any(-1)
        need = (
            ~waiting & ~st[L.FINISHED] & (~st[L.STARTED] | (st[L.SINCE_QUERY] >= cfg.replan_every) | no_chunk)
        )
        if not need.any():
            return
        idx = need.nonzero().flatten()
        cache, n_in = self.backend.encode(obs.index(idx), [self._prefix(td, st, i) for i in idx.tolist()])
        if cfg.method == "flat":
            self._act(st, obs, idx, cache)
            return
        decision = self.backend.decide(cache).long()  # (len(idx),)
        if cfg.force_reasoning_at_start:
            decision[~st[L.STARTED][idx]] = keys.BOR
        capped = (decision == keys.BOR) & (st[L.CONSECUTIVE][idx] >= cfg.max_consecutive_reasoning)
        decision[capped] = keys.BOA
        st[L.NUM_FORCED_ACT][idx[capped]] += 1

        bor = decision == keys.BOR
        if bor.any():
            sub = bor.nonzero().flatten()
            r_cache = cache if bool(bor.all()) else subset_cache(cache, sub)
            t0 = time.perf_counter()
            texts, n_out = self.backend.reason(r_cache)
            wall = (time.perf_counter() - t0) / len(texts)
            for j, i in enumerate(idx[sub].tolist()):
                adopted = self._adopt_reasoning(st, obs, i, texts[j])
                lat = cfg.latency.reasoning_call(texts[j], n_out[j])
                st[L.REASONING_TIME][i] += lat
                st[L.REASONING_WALL][i] += wall
                st[L.NUM_REASONING][i] += 1
                st[L.CONSECUTIVE][i] += 1
                if not adopted and cfg.act_after_unparseable:
                    st[L.CONSECUTIVE][i] = cfg.max_consecutive_reasoning  # the next query acts
                st[L.DECISION][i] = keys.BOR
                # Algorithm 1: reasoning takes this control step; the robot stands still
                hold[i] = True
                st[L.SINCE_QUERY][i] = cfg.replan_every - 1  # ask again at the next step
                if cfg.hold_for_latency:
                    st[L.HOLD_STEPS][i] = max(0, math.ceil(lat * cfg.fps) - 1)
            ensemble.clear(st[L.CHUNK_AGE], _mask(n, idx[sub]))
        boa = ~bor
        if boa.any():
            sub = boa.nonzero().flatten()
            a_cache = cache if bool(boa.all()) else subset_cache(cache, sub)
            st[L.CONSECUTIVE][idx[sub]] = 0
            self._act(st, obs, idx[sub], a_cache)


def _as_count(t: torch.Tensor, n: int) -> torch.Tensor:
    """``utterance_count`` as (n,) int64 (gymnasium's Discrete arrives one-hot through TorchRL)."""
    if t.numel() == n:
        return t.reshape(n).long()
    return t.reshape(n, -1).long().argmax(-1)


def _mask(n: int, idx: torch.Tensor) -> torch.Tensor:
    m = torch.zeros(n, dtype=torch.bool)
    m[idx] = True
    return m
