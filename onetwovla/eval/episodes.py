"""Per-episode bookkeeping of the paper's metrics (Sec. 4), read from the simulator's ``info`` events.

``EpisodeEvents`` turns the event lists of ``info["events"]`` into cumulative numeric counters
(numeric so they pass through TorchRL's info reader and collectors):

=========================  ====================================================================
``ev.success``             the task succeeded at some step of the episode
``ev.subtasks``            ``subtask_done`` events
``ev.failures``            errors that happened (``failure`` events, injected or not)
``ev.recovered``           failures followed by a completed subtask (the failed step was redone)
``ev.error_streaks``       runs of failures with no completed subtask between them (a miss and
                           its misses on the retries: one streak; the paper's injected error)
``ev.streaks_recovered``   streaks that ended in a completed subtask
``ev.interactions``        human requests / interruptions (``human_said`` not of kind ``answer``)
``ev.requests_followed``   human requests the robot carried out (``request_done`` events)
``ev.questions``           times the robot spoke (``robot_said``)
``ev.answers``             human answers to the robot's questions
``ev.reference_type``      grounding reference type index in ``REFERENCE_TYPES`` (-1: none)
``ev.close_target_mm``     grounding: the tool point's distance to the target's grasp point at
                           the episode's first close, in mm (-1: no close yet, or no such task)
``ev.close_on_target``     grounding: 1 when that first close was nearest the target among the
                           scene's objects, 0 when nearest another one (-1: no close)
``ev.close_step``          grounding: the control step of that first close (-1: no close)
``ev.close_xy_mm``         grounding: its horizontal distance to the target's grasp point, mm
``ev.close_above_mm``      grounding: its height above the target's grasp point, mm (signed;
                           read it only where the others are set)
``ev.close_toward``        grounding: 1 when that close, more than ``MISS_XY_CM`` across from
                           the target, points at another scene object, 0 when at none (-1: no
                           close, or one within ``MISS_XY_CM`` across)
``ev.close_toward_chance_pm`` grounding: the share of directions that would point at another
                           object in that layout, per mille (-1 where ``ev.close_toward`` is)
=========================  ====================================================================

An interaction counts as handled when the episode then succeeds (the human's request changes
what success means in these tasks), matching the paper's subtask-level count per interaction.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import gymnasium as gym
import numpy as np
import torch

REFERENCE_TYPES: tuple[str, ...] = ("name", "spatial", "attribute", "semantic")
STALL_STEPS = 40
"""Steps in place (2 s at 20 Hz) at the end of a failed episode that make it a stall. The
demonstrations never stay in place that long: the experts hold still 4 frames at a reasoning point
and the simulated human answers 3 frames after a question (the longest such run in the Hotpot,
``hotpot_hri``, ``hotpot_regrasp`` and ``hotpot_recovery`` collections is 7 frames)."""


def steps_in_place(proprio) -> int:
    """Trailing steps of a proprio path (T, 7) that stay in place around its last row
    (:func:`onetwovla.policy.layout.in_place`, the rule the policy's ``unstick_after`` counts by):
    0 when the last step moved, ``T - 1`` when the robot never left."""
    from onetwovla.policy.layout import in_place

    p = torch.as_tensor(np.asarray(proprio), dtype=torch.float64)
    if len(p) < 2:
        return 0
    away = torch.nonzero(~in_place(p, p[-1])).flatten()
    return len(p) - 1 - (int(away[-1]) + 1 if len(away) else 0)


COUNTERS = (
    "ev.success",
    "ev.subtasks",
    "ev.failures",
    "ev.recovered",
    "ev.error_streaks",
    "ev.streaks_recovered",
    "ev.interactions",
    "ev.requests_followed",
    "ev.questions",
    "ev.answers",
    "ev.reference_type",
    "ev.close_target_mm",
    "ev.close_on_target",
    "ev.close_step",
    "ev.close_xy_mm",
    "ev.close_above_mm",
    "ev.close_toward",
    "ev.close_toward_chance_pm",
)
NO_CLOSE = (
    "ev.close_target_mm",
    "ev.close_on_target",
    "ev.close_step",
    "ev.close_xy_mm",
    "ev.close_toward",
    "ev.close_toward_chance_pm",
)
"""Counters that read -1 until the episode's first close (the last two stay -1 after a close
within ``MISS_XY_CM`` across of the target, which has no direction)."""


class EpisodeEvents(gym.Wrapper):
    """Adds the cumulative counters above to ``info`` at reset and every step."""

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.c = {k: 0 for k in COUNTERS}
        self.c.update(dict.fromkeys(NO_CLOSE, -1))
        self.pending_failures = 0
        ref = info.get("reference_type")
        if ref is None:
            ref = getattr(self.env.unwrapped, "reference_type", None)
        self.c["ev.reference_type"] = REFERENCE_TYPES.index(ref) if ref in REFERENCE_TYPES else -1
        self._events(info)
        return obs, self._info(info)

    def step(self, action):
        obs, r, term, trunc, info = self.env.step(action)
        self._events(info)
        if info.get("success"):
            self.c["ev.success"] = 1
        return obs, r, term, trunc, self._info(info)

    def _events(self, info: dict) -> None:
        for ev in info.get("events", ()):
            kind = ev.get("type")
            if kind == "failure":
                self.c["ev.failures"] += 1
                self.c["ev.error_streaks"] += int(self.pending_failures == 0)
                self.pending_failures += 1
            elif kind == "subtask_done":
                self.c["ev.subtasks"] += 1
                self.c["ev.recovered"] += self.pending_failures
                self.c["ev.streaks_recovered"] += int(self.pending_failures > 0)
                self.pending_failures = 0
            elif kind == "human_said":
                key = "ev.answers" if ev.get("kind") == "answer" else "ev.interactions"
                self.c[key] += 1
            elif kind == "robot_said":
                self.c["ev.questions"] += 1
            elif kind == "request_done":
                self.c["ev.requests_followed"] += 1
            elif kind == "first_close":
                self.c["ev.close_target_mm"] = round(10.0 * float(ev["target_cm"]))
                self.c["ev.close_on_target"] = int(bool(ev["on_target"]))
                self.c["ev.close_step"] = int(ev["frame"])
                self.c["ev.close_xy_mm"] = round(10.0 * float(ev["target_xy_cm"]))
                self.c["ev.close_above_mm"] = round(10.0 * float(ev["above_target_cm"]))
                if ev["toward"] is not None:  # a miss across: does it point at another object
                    self.c["ev.close_toward"] = int(bool(ev["toward"]))
                    self.c["ev.close_toward_chance_pm"] = round(1000.0 * float(ev["toward_chance"]))

    def _info(self, info: dict) -> dict:
        out = dict(info)
        out["success"] = np.bool_(info.get("success", False))
        out.update({k: np.int64(v) for k, v in self.c.items()})
        return out


@dataclass
class EpisodeResult:
    """One evaluated episode."""

    task: str
    seed: int
    success: bool
    steps: int
    subtasks: int = 0
    failures: int = 0
    """Errors: every ``failure`` event (each close on nothing counts, retries included)."""
    recovered: int = 0
    """Failures followed by a completed subtask."""
    error_streaks: int = 0
    """Runs of failures with no completed subtask between them: an injected miss and the misses of
    its retries count one (the paper's recovery counts one per injected error)."""
    streaks_recovered: int = 0
    """Streaks that ended in a completed subtask (the failed step was redone)."""
    interactions: int = 0
    interactions_handled: int = 0
    """Interactions of an episode that succeeded (the paper's count)."""
    interactions_followed: int = 0
    """Interactions whose request the robot carried out (Hotpot: the vegetable the human named went
    into the strainer after the answer; Cocktail: the swapped-in vodka was poured), success or not."""
    questions: int = 0
    answers: int = 0
    reference_type: str | None = None
    first_close_cm: float | None = None
    """Grounding tasks: the tool point's distance to the target's grasp point at the episode's first
    close of the gripper (None: it never closed)."""
    first_close_on_target: bool | None = None
    """Grounding tasks: that first close was nearer the target than any other scene object (the
    action's choice of object, grasped or not); None: it never closed."""
    first_close_step: int | None = None
    """Grounding tasks: the control step of that first close (None: it never closed)."""
    first_close_xy_cm: float | None = None
    """Grounding tasks: the first close's horizontal distance to the target's grasp point."""
    first_close_above_cm: float | None = None
    """Grounding tasks: the first close's height above the target's grasp point (negative: below)."""
    first_close_toward: bool | None = None
    """Grounding tasks: the first close missed the target by more than ``MISS_XY_CM`` across, in the
    direction of another scene object (``onetwovla.envs.tasks.grounding.miss_direction``; the
    summary counts it where the close was nearest the target); None: no close, or one within
    ``MISS_XY_CM`` across."""
    first_close_toward_chance: float | None = None
    """The share of directions that point at another scene object in that episode's layout: what
    ``first_close_toward`` would be on average for a miss in a random direction."""
    num_reasoning: int = 0
    num_unparseable: int = 0
    num_truncated: int = 0
    """Generated reasoning that repeated a field label (no end token) and was read up to the repeat."""
    num_forced_act: int = 0
    claimed_finished: bool = False
    """The policy's reasoning said the task was complete (``policy.finished``: it then stands
    still, Algorithm 1's loop condition); with ``success`` False, a false finish."""
    still_at_end: int = 0
    """Control steps at the episode's end over which the robot stayed in place
    (:func:`steps_in_place`). With ``success`` and ``claimed_finished`` False and at least
    ``STALL_STEPS`` of them, a stall: the policy stopped where it should have gone on."""
    reasoning_time_s: float = 0.0
    """Modelled reasoning seconds (the latency model); for the dual-system, the steps System Two was
    busy, so a call still in flight when the episode ends counts up to the end."""
    reasoning_wall_s: float = 0.0
    completion_time_s: float = 0.0
    """Robot time: control steps at 20 Hz plus the modelled reasoning latency the robot stood still
    for (sequential reasoning); for the dual-system, reasoning runs alongside acting."""
    video: str | None = None
    reasoning: list[dict] = field(default_factory=list, repr=False)
    """Every reasoning step of the episode, ``{"step", "text"}``: the R in force after it, decoded
    (an unparseable generation keeps the previous R and is counted in ``num_unparseable``). What a
    false finish or a loop said, for every episode; the videos show only the first few."""
    trace: list[dict] = field(default_factory=list, repr=False)

    @property
    def stalled(self) -> bool:
        """A failed episode that ended with ``STALL_STEPS`` or more steps in place and no claim of
        a finished task."""
        return not self.success and not self.claimed_finished and self.still_at_end >= STALL_STEPS

    def to_dict(self) -> dict:
        d = asdict(self)
        d.pop("trace")
        return d
