"""Supervision rules: what a training sample at frame t of an annotated episode teaches.

Implements the paper's appendix "Robot Data Intervals" with the authors' probabilities:

Reasoning interval ``[s, e)`` (R = reasoning in force, R_hat = updated reasoning):
  with p_stale(t) = 0.8 -> 0.4 linearly over the interval, R is stale:
    * first interval (nothing reasoned yet): ``[BOR]`` + R_hat, reference = current frame
      (``FIRST_REASON``);
    * else with p = 0.7: ``[BOR]`` + R_hat given R, reference from R's frames (``REASON``);
    * else: actions given R, the decision unsupervised (``ACT_STALE``: the robot must act sensibly
      even if it failed to re-reason in time);
  else R_hat is in the prefix: ``[BOA]`` + actions, reference from ``[s, t]`` (``ACT_FRESH``); in the
  last interval of the episode the action chunk is frozen to its first action so that the robot
  learns to stop (``ACT_FINAL``).
Acting interval: ``[BOA]`` + actions given R (``ACT``); where an outdated R' is annotated, with
  p = 0.4 -> 0 linearly, only ``[BOR]`` is supervised given R' (``OUTDATED_BOR``). Optionally (not
  in the paper, off by default) with p = ``confirm_reasoning`` the reasoning text is R itself given
  R, the decision unsupervised (``CONFIRM``): what reasoning at a frame that finished no step says.
Robot question (0.2 / 0.2 / 0.2 / 0.4): R -> ``[BOR]`` + R_hat with the question (``QUESTION_ASK``);
  R_hat and the question in the dialogue -> ``[BOA]`` + frozen actions while waiting
  (``QUESTION_WAIT``: the prefix the deployed policy holds once it has spoken); answer in the prefix ->
  ``[BOR]`` + reasoning after the answer (``QUESTION_REASON``); that reasoning -> ``[BOA]`` + actions
  (``QUESTION_ACT``).
Human intervention (0.3 / 0.4 / 0.3): R -> actions (``INTERVENTION_BEFORE``); utterance in the prefix
  -> ``[BOR]`` + R_hat (``INTERVENTION_REASON``); R_hat -> ``[BOA]`` + actions (``INTERVENTION_ACT``).
Grounding alternatives: one (instruction, R, R_hat) drawn uniformly; in the reasoning interval the
  actions are learnt from R_hat (``GROUNDING_ACT``; ``[BOR]`` + R_hat only with
  ``grounding_pred_reasoning``, default 0 as in the authors' code), in the acting interval from R
  (``GROUNDING_FOLLOW``).
Vision-language episodes: ``[BOR]`` + reasoning, no proprio or actions (``VISION_LANGUAGE``).

The proprio history is dropped (replaced by the current state) with p = 0.2, because at deployment
the robot stands still while it reasons; otherwise it is clamped to start no earlier than the
reference frame.

Baseline prefix modes: ``"instruction"`` (flat pi0: instruction and interaction only, decision
unsupervised, actions always) and ``"next_step"`` (the dual-system action model: instruction plus
the current next-step command).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from onetwovla.data import keys
from onetwovla.data.annotation import EpisodeAnnotation, Interval
from onetwovla.data.prompt import context_text, human_line, prefix_text, robot_line
from onetwovla.data.reasoning import ReasoningContent

PREFIX_MODES = ("reasoning", "instruction", "next_step")


class Case(enum.IntEnum):
    """Supervision case ids (stored in ``info.case``)."""

    VISION_LANGUAGE = 0
    FIRST_REASON = 1
    REASON = 2
    ACT_STALE = 3
    ACT_FRESH = 4
    ACT_FINAL = 5
    ACT = 6
    OUTDATED_BOR = 7
    QUESTION_ASK = 8
    QUESTION_WAIT = 9
    QUESTION_REASON = 10
    QUESTION_ACT = 11
    INTERVENTION_BEFORE = 12
    INTERVENTION_REASON = 13
    INTERVENTION_ACT = 14
    GROUNDING_REASON = 15
    GROUNDING_ACT = 16
    GROUNDING_FOLLOW = 17
    FLAT = 18
    NEXT_STEP = 19
    CONFIRM = 20


def _check_prob(name: str, p: float) -> None:
    if not 0.0 <= p <= 1.0:
        raise ValueError(f"SupervisionConfig.{name}={p} must be a probability in [0, 1]")


@dataclass(frozen=True)
class SupervisionConfig:
    """Probabilities of the supervision rules; defaults are the authors' values."""

    prefix_mode: str = "reasoning"
    """"reasoning" (OneTwoVLA), "instruction" (flat pi0 baseline), "next_step" (dual-system action model)."""
    stale_start: float = 0.8
    """P(stale R) at the first frame of a reasoning interval; falls linearly to ``stale_end``."""
    stale_end: float = 0.4
    pred_reasoning: float = 0.7
    """Given stale R outside the first interval: P(teach [BOR] + reasoning) vs. acting on stale R."""
    use_outdated: bool = True
    """Teach [BOR] from outdated reasoning in acting intervals (appendix, 'optional')."""
    outdated_start: float = 0.4
    outdated_end: float = 0.0
    question_probs: tuple[float, float, float, float] = (0.2, 0.2, 0.2, 0.4)
    """(ask, wait, reason on answer, act on answer) in robot-question intervals."""
    intervention_probs: tuple[float, float, float] = (0.3, 0.4, 0.3)
    """(act before, reason on utterance, act after) in human-intervention intervals."""
    grounding_pred_reasoning: float = 0.0
    """P([BOR] + reasoning) in grounding reasoning intervals; 0 as the authors (the reasoning is
    learnt from vision-language data, otherwise robot data would dominate it)."""
    drop_state_history: float = 0.2
    """P(replace the proprio history by the current state): the robot stands still while reasoning."""
    history_floor_at_reference: bool = True
    """OneTwoVLA samples: the proprio history reads no frame before the sample's reference frame
    (drawn from the interval's start to now, as the authors draw the reference image), so it is
    cut short wherever that frame falls, as the deployed policy restarts its history at a
    reasoning step. ``False``: the full history, cut only by ``drop_state_history`` (the
    authors' rule). On Hotpot neither was better beyond the spread of training seeds (docs/results.md)."""
    freeze_final: bool = True
    """Freeze the action chunk in the final interval so that the robot learns to stop."""
    confirm_reasoning: float = 0.0
    """P(a frame of an acting interval teaches the reasoning text R given R itself, with the
    decision and the actions unsupervised: ``CONFIRM``). Not in the paper, which supervises reasoning
    text only where a step was finished, so every R in its data is followed by the next step's R.
    A policy that decides to reason where nothing was finished (a grasp that closed on nothing
    and lifted the empty gripper as the demonstrations lift the strainer) then reasons its way to
    the next step: on plain Hotpot, to "The task is complete." With this rule the reasoning has
    seen both at a reasoning point's R (the same R where the step is not done, the next one where
    it is), so it must read the observation to choose. On Hotpot at 7,000 steps, 0.05 left no
    false finish in 40 episodes over two training seeds (7 of 40 without), but the robot did not
    regrasp after the reasoning restated the lift: 27/40 against 22/40 (docs/results.md, "Runs of
    the main job"). On ``hotpot_recovery``, whose data hold the regrasp, it scored 5/20 and 18/20
    against 8/20 and 13/20 (training seeds 1 and 2; no false finish against 14); at seed 1 the
    reasoning went back from the failure's R to the R before the miss and restated it, up to 120
    times an episode (docs/results.md, "A reasoning that restates R, on the recovery task").
    0 = the authors' rules."""
    reasoning_dropout: float = 0.0
    """OneTwoVLA only: P(a robot sample is drawn as a flat one instead: instruction prefix,
    reference = current frame, actions supervised, no decision). Condition dropout as in
    classifier-free guidance; makes the action expert read the observation rather than lean on
    the reasoning text alone. 0 = the authors' rules."""

    def __post_init__(self) -> None:
        if self.prefix_mode not in PREFIX_MODES:
            raise ValueError(f"SupervisionConfig.prefix_mode={self.prefix_mode!r}: use one of {PREFIX_MODES}")
        for name in (
            "stale_start",
            "stale_end",
            "pred_reasoning",
            "outdated_start",
            "outdated_end",
            "grounding_pred_reasoning",
            "drop_state_history",
            "reasoning_dropout",
            "confirm_reasoning",
        ):
            _check_prob(name, getattr(self, name))
        for name, n in (("question_probs", 4), ("intervention_probs", 3)):
            probs = tuple(getattr(self, name))
            object.__setattr__(self, name, probs)
            if len(probs) != n or any(p < 0 for p in probs) or abs(sum(probs) - 1.0) > 1e-6:
                raise ValueError(
                    f"SupervisionConfig.{name}={probs} must be {n} non-negative numbers summing to 1"
                )


@dataclass(frozen=True)
class SampleSpec:
    """What one training sample at ``frame`` of ``episode`` contains and supervises.

    ``(episode, interval, alternative, case)`` determines every text field, so token ids can be
    cached under ``text_key``.
    """

    case: Case
    episode: int
    frame: int
    interval: int
    alternative: int
    instruction: str
    interaction: tuple[str, ...]
    context: ReasoningContent | str | None
    """Reasoning R in the prefix (None: nothing reasoned yet; a str: the next-step command)."""
    decision: int
    """``keys.BOR``, ``keys.BOA`` or ``keys.IGNORE``."""
    reasoning_target: ReasoningContent | None
    """Reasoning text to supervise after ``[BOR]`` (None: no reasoning tokens)."""
    supervise_actions: bool
    action_frozen: bool
    drop_state_history: bool
    reference: tuple[int, int]
    """Frames ``[a, b)`` the reference images may come from."""
    reference_frame: int
    state_floor: int
    """Earliest frame the proprio history may read (history indices are clamped to it)."""
    has_state: bool = True
    variant: int = 0
    """Distinguishes texts of one case that depend on the frame (baseline modes: before/after the
    interaction turn of the interval)."""

    @property
    def text_key(self) -> tuple[int, int, int, int, int]:
        return (self.episode, self.interval, self.alternative, int(self.case), self.variant)

    def prefix_text(self, keep_scene: bool = True, keep_plan: bool = True) -> str:
        """The prefix text; ``keep_scene=False`` / ``keep_plan=False`` leave the context's scene
        description / plan out (``OneTwoVLAConfig.context_scene`` / ``context_plan``)."""
        return prefix_text(
            self.instruction, self.interaction, context_text(self.context, keep_scene, keep_plan)
        )

    def target_text(self) -> str | None:
        return None if self.reasoning_target is None else self.reasoning_target.render()

    @property
    def decision_token(self) -> int:
        """The suffix's first token: ``[BOR]`` where the decision is BOR or reasoning text follows
        (``CONFIRM`` leaves its decision unsupervised), ``[BOA]`` otherwise."""
        return keys.BOR if self.decision == keys.BOR or self.reasoning_target is not None else keys.BOA


def linear_prob(start: int, end: int, now: int, p_start: float, p_end: float) -> float:
    """Linear interpolation from ``p_start`` at ``start`` to ``p_end`` at ``end`` (exclusive)."""
    if not start <= now < end:
        raise ValueError(f"frame {now} is outside [{start}, {end})")
    return p_start - (p_start - p_end) * (now - start) / (end - start)


def sample_spec(
    annotation: EpisodeAnnotation,
    frame: int,
    rng: np.random.Generator,
    cfg: SupervisionConfig | None = None,
) -> SampleSpec:
    """Draw the supervision of one sample at ``frame`` (module docstring lists the cases)."""
    cfg = cfg or SupervisionConfig()
    idx, iv = annotation.interval_at(frame)
    t = frame
    here = (t, t + 1)
    ctx = _Ctx(annotation, idx, iv, t)

    if annotation.vision_language:
        alt = int(rng.integers(len(iv.grounding)))
        g = iv.grounding[alt]
        return ctx.spec(
            Case.VISION_LANGUAGE,
            cfg,
            rng,
            g.reasoning,
            keys.BOR,
            g.updated,
            False,
            here,
            instruction=g.instruction,
            alternative=alt,
            has_state=False,
        )
    if cfg.prefix_mode == "instruction":
        return _flat_spec(ctx, cfg, rng)
    if cfg.prefix_mode == "reasoning" and cfg.reasoning_dropout > 0 and rng.random() < cfg.reasoning_dropout:
        return _flat_spec(ctx, cfg, rng)
    if cfg.prefix_mode == "next_step":
        return _next_step_spec(ctx, cfg, rng)

    own_ref = iv.reference if iv.reference is not None else here
    since_start = (iv.start, t + 1)
    if iv.grounding:
        alt = int(rng.integers(len(iv.grounding)))
        g = iv.grounding[alt]
        if iv.is_reasoning:
            if rng.random() < cfg.grounding_pred_reasoning:
                return ctx.spec(
                    Case.GROUNDING_REASON,
                    cfg,
                    rng,
                    g.reasoning,
                    keys.BOR,
                    g.updated,
                    False,
                    here,
                    instruction=g.instruction,
                    alternative=alt,
                )
            ref = (iv.reference[0], t + 1) if iv.reference is not None else since_start
            return ctx.spec(
                Case.GROUNDING_ACT,
                cfg,
                rng,
                g.updated,
                keys.BOA,
                None,
                True,
                ref,
                instruction=g.instruction,
                alternative=alt,
            )
        return ctx.spec(
            Case.GROUNDING_FOLLOW,
            cfg,
            rng,
            g.reasoning,
            keys.BOA,
            None,
            True,
            own_ref,
            instruction=g.instruction,
            alternative=alt,
        )

    if iv.question is not None:
        q = iv.question
        turns = (*iv.interaction, robot_line(q.question), human_line(q.answer))
        case = _choose(rng, cfg.question_probs)
        if case == 0:
            return ctx.spec(Case.QUESTION_ASK, cfg, rng, iv.reasoning, keys.BOR, iv.updated, False, here)
        if case == 1:
            # the robot has said its question (the policy appends it to the dialogue as it speaks)
            asked = (*iv.interaction, robot_line(q.question))
            return ctx.spec(
                Case.QUESTION_WAIT,
                cfg,
                rng,
                iv.updated,
                keys.BOA,
                None,
                True,
                here,
                frozen=True,
                interaction=asked,
            )
        if case == 2:
            return ctx.spec(
                Case.QUESTION_REASON,
                cfg,
                rng,
                iv.updated,
                keys.BOR,
                q.after_answer,
                False,
                here,
                interaction=turns,
            )
        return ctx.spec(
            Case.QUESTION_ACT, cfg, rng, q.after_answer, keys.BOA, None, True, since_start, interaction=turns
        )

    if iv.intervention is not None:
        turns = (*iv.interaction, human_line(iv.intervention.utterance))
        case = _choose(rng, cfg.intervention_probs)
        if case == 0:
            return ctx.spec(Case.INTERVENTION_BEFORE, cfg, rng, iv.reasoning, keys.BOA, None, True, own_ref)
        if case == 1:
            return ctx.spec(
                Case.INTERVENTION_REASON,
                cfg,
                rng,
                iv.reasoning,
                keys.BOR,
                iv.updated,
                False,
                own_ref,
                interaction=turns,
            )
        return ctx.spec(
            Case.INTERVENTION_ACT, cfg, rng, iv.updated, keys.BOA, None, True, since_start, interaction=turns
        )

    if iv.is_reasoning:
        p_stale = linear_prob(iv.start, iv.end, t, cfg.stale_start, cfg.stale_end)
        if rng.random() < p_stale:
            if iv.reasoning is None:
                return ctx.spec(Case.FIRST_REASON, cfg, rng, None, keys.BOR, iv.updated, False, here)
            if rng.random() < cfg.pred_reasoning:
                return ctx.spec(Case.REASON, cfg, rng, iv.reasoning, keys.BOR, iv.updated, False, own_ref)
            return ctx.spec(Case.ACT_STALE, cfg, rng, iv.reasoning, keys.IGNORE, None, True, own_ref)
        final = cfg.freeze_final and idx == len(annotation.intervals) - 1
        return ctx.spec(
            Case.ACT_FINAL if final else Case.ACT_FRESH,
            cfg,
            rng,
            iv.updated,
            keys.BOA,
            None,
            True,
            since_start,
            frozen=final,
        )

    if cfg.use_outdated and iv.outdated is not None:
        p_out = linear_prob(iv.start, iv.end, t, cfg.outdated_start, cfg.outdated_end)
        if rng.random() < p_out:
            return ctx.spec(
                Case.OUTDATED_BOR, cfg, rng, iv.outdated, keys.BOR, None, False, iv.outdated_reference
            )  # type: ignore[arg-type]
    if cfg.confirm_reasoning > 0 and iv.reasoning is not None and rng.random() < cfg.confirm_reasoning:
        return ctx.spec(Case.CONFIRM, cfg, rng, iv.reasoning, keys.IGNORE, iv.reasoning, False, own_ref)
    return ctx.spec(Case.ACT, cfg, rng, iv.reasoning, keys.BOA, None, True, own_ref)


def _choose(rng: np.random.Generator, probs: tuple[float, ...]) -> int:
    u = rng.random()
    acc = 0.0
    for i, p in enumerate(probs):
        acc += p
        if u < acc:
            return i
    return len(probs) - 1


class _Ctx:
    def __init__(self, annotation: EpisodeAnnotation, idx: int, iv: Interval, t: int):
        self.a, self.idx, self.iv, self.t = annotation, idx, iv, t

    def spec(
        self,
        case: Case,
        cfg: SupervisionConfig,
        rng: np.random.Generator,
        context: ReasoningContent | None,
        decision: int,
        target: ReasoningContent | None,
        actions: bool,
        reference: tuple[int, int],
        *,
        frozen: bool = False,
        interaction: tuple[str, ...] | None = None,
        instruction: str | None = None,
        alternative: int = -1,
        has_state: bool = True,
        allow_drop: bool = True,
        variant: int = 0,
        floor_at_reference: bool = True,
    ) -> SampleSpec:
        t = self.t
        a, b = reference
        ref_frame = int(rng.integers(a, b)) if b > a + 1 else a
        drop = allow_drop and has_state and bool(rng.random() < cfg.drop_state_history)
        at_ref = floor_at_reference and cfg.history_floor_at_reference
        floor = t if drop else (min(ref_frame, t) if at_ref else 0)
        return SampleSpec(
            case=case,
            episode=self.a.episode,
            frame=t,
            interval=self.idx,
            alternative=alternative,
            instruction=self.a.instruction if instruction is None else instruction,
            interaction=self.iv.interaction if interaction is None else tuple(interaction),
            context=context,
            decision=decision,
            reasoning_target=target,
            supervise_actions=actions and has_state,
            action_frozen=frozen,
            drop_state_history=drop,
            reference=(a, b),
            reference_frame=ref_frame,
            state_floor=floor if has_state else t,
            has_state=has_state,
            variant=variant,
        )


def _late(iv: Interval, t: int) -> int:
    """1 once an interaction interval is half over (baselines hear the new turn from then on)."""
    return int((iv.question is not None or iv.intervention is not None) and t >= (iv.start + iv.end) // 2)


def _late_turns(iv: Interval, t: int) -> tuple[str, ...]:
    """Interaction turns in force at ``t`` without reasoning: new turns count from the interval's middle."""
    turns = iv.interaction
    if _late(iv, t):
        if iv.question is not None:
            turns = (*turns, robot_line(iv.question.question), human_line(iv.question.answer))
        elif iv.intervention is not None:
            turns = (*turns, human_line(iv.intervention.utterance))
    return turns


def _flat_spec(ctx: _Ctx, cfg: SupervisionConfig, rng: np.random.Generator) -> SampleSpec:
    iv, t = ctx.iv, ctx.t
    alt = int(rng.integers(len(iv.grounding))) if iv.grounding else -1
    instruction = iv.grounding[alt].instruction if alt >= 0 else None
    return ctx.spec(
        Case.FLAT,
        cfg,
        rng,
        None,
        keys.IGNORE,
        None,
        True,
        (t, t + 1),
        interaction=_late_turns(iv, t),
        instruction=instruction,
        alternative=alt,
        allow_drop=False,
        variant=_late(iv, t),
        floor_at_reference=False,
    )


def _next_step_spec(ctx: _Ctx, cfg: SupervisionConfig, rng: np.random.Generator) -> SampleSpec:
    iv, t = ctx.iv, ctx.t
    alt = int(rng.integers(len(iv.grounding))) if iv.grounding else -1
    instruction = None
    if alt >= 0:
        g = iv.grounding[alt]
        instruction = g.instruction
        fresh = g.updated if iv.is_reasoning else g.reasoning
    elif iv.question is not None:
        fresh = iv.question.after_answer if _late(iv, t) else iv.updated
    elif iv.is_reasoning:
        fresh = iv.updated
    else:
        fresh = iv.reasoning
    command = None
    if fresh is not None:
        text = fresh.next_step or fresh.free_text
        command = ReasoningContent(next_step=text).render() if text else None
    return ctx.spec(
        Case.NEXT_STEP,
        cfg,
        rng,
        command,
        keys.IGNORE,
        None,
        True,
        (t, t + 1),
        interaction=_late_turns(iv, t),
        instruction=instruction,
        alternative=alt,
        allow_drop=False,
        variant=_late(iv, t),
        floor_at_reference=False,
    )
