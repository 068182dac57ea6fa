"""The pluggable vision-language annotator and captioner, driven by a deterministic fake model."""

import json

import gymnasium as gym
import numpy as np
import pytest

import onetwovla.envs  # noqa: F401
from onetwovla.annotate.assemble import assemble
from onetwovla.annotate.captioners import SCENE_PROMPT, VLMCaptioner
from onetwovla.annotate.evaluate import score_intervals
from onetwovla.annotate.intervals import (
    AnnotatorError,
    EpisodeView,
    VLMIntervalAnnotator,
    subsample,
)
from onetwovla.annotate.plan import PlanSpec
from onetwovla.envs.annotate import annotate as simulator_annotation
from onetwovla.envs.rollout import run_expert


class FakeVLM:
    """Answers the interval prompt with the subsampled frames nearest to known completion frames,
    and the scene prompt with a sentence naming the frame's mean brightness; records every call."""

    def __init__(self, completions: dict[str, int] | None = None, answer: str | None = None):
        self.completions = completions or {}
        self.answer = answer
        self.calls: list[tuple[str, int]] = []
        self.n_frames = 0

    def generate(self, prompt, images):
        self.calls.append((prompt, len(images)))
        assert all(img.dtype == np.uint8 and img.ndim == 3 for img in images)
        if prompt.startswith(SCENE_PROMPT.split("{")[0]):
            return f"A scene of brightness {int(np.mean(images[0]))}.\n"
        if self.answer is not None:
            return self.answer
        idx = subsample(self.n_frames, len(images))
        items = [{"label": "start", "frame": 0}]
        for label, frame in self.completions.items():
            items.append({"label": label, "frame": int(np.argmin(np.abs(idx - frame)))})
        return "Here you go:\n" + json.dumps(items)


@pytest.fixture(scope="module")
def demo():
    env = gym.make("onetwovla/TomatoEgg-v0", image_size=16, slip_prob=1.0)
    d = run_expert(env, seed=3)
    return d, simulator_annotation(d), tuple(env.unwrapped.plan)


def _view(d):
    return EpisodeView(
        7,
        d.arrays["proprio"],
        d.arrays["action"],
        images={"base": d.arrays["images.base"], "wrist": d.arrays["images.wrist"]},
        objects=d.arrays["objects"],
        task=d.instruction,
    )


def test_fake_vlm_places_intervals_from_32_frames(demo):
    d, truth, plan_steps = demo
    plan = PlanSpec(d.instruction, plan_steps)
    r = truth.reasoning_intervals
    # the simulator's truth: start, the slip while pouring the oil, then the four completions
    completions = {"failure:1": r[1].start, **{f"done:{k}": iv.start for k, iv in enumerate(r[2:], start=1)}}
    vlm = FakeVLM(completions)
    vlm.n_frames = d.num_frames
    points = VLMIntervalAnnotator(vlm).annotate(_view(d), plan)
    prompt, n_images = vlm.calls[0]
    assert n_images == 32
    for step in plan_steps:
        assert step in prompt
    assert "failure:1" in prompt and "done:4" in prompt and d.instruction in prompt
    assert [p.kind for p in points] == ["start", "failure", "subtask", "subtask", "subtask", "subtask"]
    idx = subsample(d.num_frames, 32)
    assert all(p.start in idx for p in points)  # frames come from the subsampled ones
    ann = assemble(_view(d), plan, points, VLMCaptioner(vlm))
    score = score_intervals(ann, truth, tolerance=d.num_frames // 64 + 1)
    assert score.correct == score.truths == 6
    # stage 2: scene descriptions from the captioner, the midpoint frame of each interval
    first = ann.intervals[0].updated
    assert first.scene.startswith("A scene of brightness") and first.plan == plan_steps
    assert sum(1 for p, _ in vlm.calls if p.startswith(SCENE_PROMPT.split("{")[0])) == 6


@pytest.mark.parametrize(
    "answer,match",
    [
        ("I cannot tell.", "no JSON list"),
        ('[{"label": "done:1", "frame": 99}]', "frame 99"),
        ('[{"label": "finish", "frame": 3}]', "unknown label"),
        ('[{"label": "done:1", "frame": 3}]', r"subtask\(s\) \[2, 3, 4\]"),
        (
            '[{"label": "done:2", "frame": 3}, {"label": "done:1", "frame": 9}, '
            '{"label": "done:3", "frame": 10}, {"label": "done:4", "frame": 12}]',
            "out of order",
        ),
    ],
)
def test_bad_model_answers_name_the_episode(demo, answer, match):
    d, _, plan_steps = demo
    with pytest.raises(AnnotatorError, match=match) as err:
        VLMIntervalAnnotator(FakeVLM(answer=answer)).annotate(_view(d), PlanSpec(d.instruction, plan_steps))
    assert "episode 7" in str(err.value)


def test_vlm_annotator_needs_images(demo):
    d, _, plan_steps = demo
    view = EpisodeView(7, d.arrays["proprio"])
    with pytest.raises(AnnotatorError, match="no 'base' images"):
        VLMIntervalAnnotator(FakeVLM()).annotate(view, PlanSpec(d.instruction, plan_steps))


def test_subsample_is_uniform():
    idx = subsample(310, 32)
    assert len(idx) == 32 and idx[0] == 0 and idx[-1] == 309
    assert np.ptp(np.diff(idx)) <= 1
    assert np.array_equal(subsample(10, 32), np.arange(10))
