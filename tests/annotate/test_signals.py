import numpy as np

from onetwovla.annotate import signals as sig
from onetwovla.annotate.plan import ANY, GRASP, RELEASE, PlanSpec, completion_event


def _track(widths, moving):
    """Proprio (T, 7): x moves 1 cm per frame where ``moving``, the width follows ``widths``."""
    t = len(widths)
    p = np.zeros((t, 7), np.float32)
    p[:, 0] = np.cumsum(np.r_[0, np.asarray(moving[:-1], float)]) * 0.01
    p[:, 6] = widths
    return p


def test_grasp_release_and_pauses():
    w = [0.08] * 5 + [0.06, 0.04, 0.03, 0.03, 0.03, 0.03, 0.03, 0.05, 0.08, 0.08, 0.08, 0.08, 0.08]
    moving = [0] * 4 + [1] * 9 + [0] * 5
    target = np.where(np.arange(len(w)) < 4, 0.08, 0.0)
    target[11:] = 0.08
    events = sig.detect_events(_track(w, moving), np.c_[np.zeros((len(w), 6)), target])
    kinds = [(e.kind, e.frame) for e in events]
    assert (sig.PAUSE, 0) in kinds
    assert (sig.GRASP, 7) in kinds  # the fingers stop on the object at frame 7
    assert (sig.RELEASE, 12) in kinds  # the width grows from frame 12
    assert any(e.kind == sig.PAUSE and e.frame >= 13 for e in events)


def test_empty_grasp_and_slip():
    # closes all the way to the command: nothing caught
    w = [0.08, 0.08, 0.05, 0.02, 0.0, 0.0, 0.0]
    target = np.array([0.08, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    ev = sig.detect_events(_track(w, [1] * 7), np.c_[np.zeros((7, 6)), target])
    assert [e.kind for e in ev if e.kind != sig.PAUSE] == [sig.EMPTY]
    # holds at 0.044 with a loose command of 0.033, then the fingers close further: a slip
    w = [0.08, 0.06, 0.044, 0.044, 0.044, 0.044, 0.033, 0.033, 0.033]
    target = np.array([0.033] * 9)
    target[0] = 0.08
    ev = sig.detect_events(_track(w, [1] * 9), np.c_[np.zeros((9, 6)), target])
    assert [(e.kind, e.frame) for e in ev if e.kind != sig.PAUSE] == [(sig.GRASP, 2), (sig.SLIP, 5)]


def test_completion_event_from_the_last_verb():
    assert completion_event("Pick up the cup and put it on the plate.") == RELEASE
    assert completion_event("Wait for the cooking process to finish, then pick up the spoon.") == GRASP
    assert completion_event("Pour the oil into the cooking machine.") == RELEASE
    assert completion_event("Wait for the soup.") == ANY


def test_augmented_plan_inserts_recovery_and_interaction():
    from onetwovla.annotate.plan import InteractionTurn

    plan = PlanSpec(
        "Make a drink.",
        ("Ask.", "Pour the rum into the glass."),
        (InteractionTurn(1, "Which one?", "Mojito.", ("Pour the lime juice into the glass.",)),),
    )
    labels = [lab for lab, _ in plan.augmented()]
    assert labels == ["failure:1", "done:1", "question:1", "answer:1", "failure:2", "done:2"]
    assert plan.executed() == ("Ask.", "Pour the lime juice into the glass.")
    assert plan.retry("Pour the rum into the glass.") == "Retry: pour the rum into the glass."
