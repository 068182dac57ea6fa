"""Gripper and motion events read from proprio (and, where present, the commanded gripper width).

The model-free stage-1 annotator (``onetwovla.annotate.intervals``) places subtask completions on
these events: a subtask that ends with an object set down ends when the gripper opens, one that
ends holding something when the fingers stop on an object; demonstrators (and the scripted
experts) hold still where the robot would reason. Failures show in the fingers too: closing all
the way (nothing was caught) or the fingers closing further while an object was held (it slipped).

Proprio layout (env contract): ``[ee pos(3), ee rotation vector(3), gripper width(1)]``; the action's
last entry is the commanded width.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

GRASP = "grasp"
RELEASE = "release"
EMPTY = "empty_grasp"
SLIP = "slip"
PAUSE = "pause"


@dataclass(frozen=True)
class SignalConfig:
    """Thresholds (metres / radians per frame at 20 Hz)."""

    width_eps: float = 1e-3
    """A finger-width change larger than this per frame is the gripper moving."""
    closed_width: float = 0.003
    """Without the commanded width: fingers closer than this hold nothing."""
    reach_margin: float = 0.002
    """Fingers within this of the commanded width were not stopped by an object."""
    min_open: float = 0.01
    """An opening smaller than this (fingers settling on a held object) is no release."""
    still_pos: float = 1e-3
    """End-effector speed below this (m/frame) counts as standing still."""
    still_rot: float = 5e-3
    min_pause: int = 3
    """Frames of standing still that make a pause."""
    recovery_window: int = 30
    """An opening within this many frames after a failure belongs to the recovery, not a subtask."""


@dataclass(frozen=True)
class Event:
    """A gripper or motion event at ``frame`` (``length``: frames the pause lasts)."""

    frame: int
    kind: str
    width: float = 0.0
    length: int = 0


def still_mask(proprio: np.ndarray, cfg: SignalConfig = SignalConfig()) -> np.ndarray:
    """(T,) bool: the end effector and the fingers do not move from frame t to t + 1 (last frame
    copies the one before)."""
    p = np.asarray(proprio, dtype=np.float64)
    if len(p) < 2:
        return np.ones(len(p), bool)
    dpos = np.linalg.norm(np.diff(p[:, :3], axis=0), axis=1)
    drot = np.linalg.norm(np.diff(p[:, 3:6], axis=0), axis=1)
    dw = np.abs(np.diff(p[:, 6]))
    s = (dpos < cfg.still_pos) & (drot < cfg.still_rot) & (dw < cfg.width_eps)
    return np.r_[s, s[-1]]


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """``[start, end)`` of every run of True."""
    m = np.r_[False, np.asarray(mask, bool), False]
    d = np.diff(m.astype(np.int8))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist()))


def detect_events(
    proprio: np.ndarray, action: np.ndarray | None = None, cfg: SignalConfig = SignalConfig()
) -> list[Event]:
    """Gripper events (grasp, release, empty grasp, slip) and pauses of one episode, by frame.

    * closing: a run of frames where the width falls; it ends at the frame the fingers stop. They
      stopped on an object (``grasp``) unless they reached the commanded width (when the action is
      known) or closed fully (``empty_grasp``). A closing that starts while an object is held and
      was not commanded is a ``slip``;
    * ``release``: the first frame of a run where the width grows;
    * ``pause``: the first frame of at least ``min_pause`` still frames (``length`` = run length).
    """
    p = np.asarray(proprio, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] < 7:
        raise ValueError(f"proprio must be (T, 7) [pos, rotvec, width], got shape {p.shape}")
    w = p[:, 6]
    target = None if action is None else np.asarray(action, dtype=np.float64)[:, -1]
    dw = np.diff(w)
    events: list[Event] = []
    holding = False
    closing = _runs(dw < -cfg.width_eps)
    opening = _runs(dw > cfg.width_eps)
    marks = sorted([(s, "close", e) for s, e in closing] + [(s, "open", e) for s, e in opening])
    for s, kind, e in marks:
        if kind == "open":
            if w[min(e, len(w) - 1)] - w[s] < cfg.min_open:  # fingers settling on a held object
                continue
            if target is not None and target[s] <= w[s] + cfg.width_eps:
                continue  # not commanded open: the fingers bounced back onto the object they hold
            if target is None and events and events[-1].kind == GRASP and s - events[-1].frame <= 2:
                continue
            events.append(Event(s + 1, RELEASE, float(w[s])))  # the width has grown from frame s + 1
            holding = False
            continue
        stop = min(e, len(w) - 1)  # frame at which the fingers stopped
        width = float(w[stop])
        # the command dropped in the last few frames (the fingers follow it one frame later)
        commanded = target is not None and target[max(0, s - 3)] > target[s] + cfg.width_eps
        if target is not None:
            reached = width <= target[stop] + cfg.reach_margin
        else:
            reached = width < cfg.closed_width
        if holding and not commanded:
            events.append(Event(s, SLIP, width))
            holding = False
        elif reached:
            events.append(Event(stop, EMPTY, width))
            holding = False
        else:
            events.append(Event(stop, GRASP, width))
            holding = True
    for s, e in _runs(still_mask(p, cfg)):
        if e - s >= cfg.min_pause:
            events.append(Event(s, PAUSE, float(w[s]), e - s))
    return sorted(events, key=lambda ev: (ev.frame, ev.kind))


def still_from(proprio: np.ndarray, frame: int, limit: int, cfg: SignalConfig = SignalConfig()) -> int:
    """End (exclusive) of the still stretch starting at ``frame``, at most ``limit`` frames long and
    at least one frame."""
    s = still_mask(proprio, cfg)
    end = frame + 1
    while end < min(len(s), frame + limit) and s[end]:
        end += 1
    return end
