import json

import pytest

from onetwovla.data.annotation import (
    ACTING,
    REASONING,
    AnnotationError,
    EpisodeAnnotation,
    Interval,
    from_cot,
    load_cot,
    read_annotations_jsonl,
    save_cot,
    to_cot,
    write_annotations_jsonl,
)
from onetwovla.data.reasoning import ReasoningContent
from onetwovla.data.synthetic import grounding_annotation, long_horizon_annotation, vision_language_annotation

R0 = ReasoningContent(scene="s", plan=("a.", "b."), history=(), next_step="a.")


def all_kinds():
    return [
        long_horizon_annotation(0, 60),
        long_horizon_annotation(1, 48, interaction="question"),
        long_horizon_annotation(2, 52, interaction="intervention"),
        grounding_annotation(3, 30),
        vision_language_annotation(4, 3),
    ]


@pytest.mark.parametrize("ann", all_kinds(), ids=lambda a: str(a.episode))
def test_dict_and_json_round_trip(ann):
    assert EpisodeAnnotation.from_dict(ann.to_dict()) == ann
    assert EpisodeAnnotation.from_json(ann.to_json()) == ann


def test_cot_round_trip(tmp_path):
    anns = all_kinds()
    cot = to_cot(anns)
    assert cot["vision_language_episode_idx"] == [4]
    seg0 = cot["0"]["segments"][0]
    assert seg0["content"] == "Instruction: " + anns[0].instruction
    assert seg0["updated_content_w_instruction"].startswith("Instruction: ")
    assert cot["0"]["segments"][-1]["end_step"] == -1
    assert cot["0"]["episode_start_interval"] == [0, anns[0].intervals[0].end]
    assert "user_answer" in cot["1"]["segments"][2]
    assert "user_intervention" in cot["2"]["segments"][2]
    assert "possible_contents" in cot["3"]["segments"][0]
    assert "outdated_content" in cot["0"]["segments"][3]
    lengths = {a.episode: a.num_frames for a in anns}
    save_cot(tmp_path / "cot.json", anns)
    back = load_cot(tmp_path / "cot.json", lengths)
    assert back == anns


def test_cot_authors_style_strings():
    # strings as the authors' code consumes them: instruction line then reasoning, last end_step -1
    cot = {
        "7": {
            "episode_start_interval": [0, 3],
            "segments": [
                {
                    "start_step": 0,
                    "end_step": 3,
                    "reference_start_step": 0,
                    "reference_end_step": 1,
                    "content": "Instruction: Dip the beef.",
                    "updated_content": "Scene description: Beef on plate. Plan: 1. Dip beef. "
                    "What I have done: Nothing. Now I need to: Dip beef.",
                    "updated_content_w_instruction": "Instruction: Dip the beef. "
                    "Scene description: Beef on plate. "
                    "Plan: 1. Dip beef. What I have done: Nothing. Now I need to: Dip beef.",
                },
                {
                    "start_step": 3,
                    "end_step": -1,
                    "reference_start_step": 0,
                    "reference_end_step": 3,
                    "content": "Instruction: Dip the beef.\nScene description: Beef on plate.\n"
                    "Plan: 1. Dip beef.\n"
                    "What I have done: Nothing.\nNow I need to: Dip beef.",
                    "updated_content": None,
                    "updated_content_w_instruction": None,
                },
            ],
        },
        "vision_language_episode_idx": [],
    }
    (ann,) = from_cot(cot, {7: 10})
    assert ann.instruction == "Dip the beef."
    assert [iv.kind for iv in ann.intervals] == [REASONING, ACTING]
    assert ann.intervals[0].updated == ann.intervals[1].reasoning
    assert ann.intervals[1].reasoning.plan == ("Dip beef.",)
    assert ann.num_frames == 10


def test_cot_errors_name_the_field():
    base = to_cot([long_horizon_annotation(0, 60)])
    with pytest.raises(AnnotationError, match="episode 0, interval 6, field 'end_step'.*num_frames"):
        from_cot(base)
    bad = json.loads(json.dumps(base))
    bad["0"]["segments"][1]["mood"] = "x"
    with pytest.raises(AnnotationError, match="interval 1, field 'mood'"):
        from_cot(bad, {0: 60})


def _iv(kind, start, end, **kw):
    return Interval(kind, start, end, **kw)


GOOD = dict(episode=5, num_frames=10, instruction="Go.")


@pytest.mark.parametrize(
    "intervals, match",
    [
        (
            [_iv(REASONING, 0, 4, updated=R0), _iv(ACTING, 3, 10, reasoning=R0, reference=(0, 4))],
            "interval 1, field 'start'.*overlaps",
        ),
        (
            [_iv(REASONING, 0, 4, updated=R0), _iv(ACTING, 5, 10, reasoning=R0, reference=(0, 4))],
            "interval 1, field 'start'.*gap",
        ),
        (
            [_iv(REASONING, 0, 4, updated=R0), _iv(ACTING, 4, 12, reasoning=R0, reference=(0, 4))],
            "interval 1, field 'end'.*past",
        ),
        (
            [_iv(REASONING, 0, 4, updated=R0), _iv(ACTING, 4, 8, reasoning=R0, reference=(0, 4))],
            "interval 1, field 'end'.*10 frames",
        ),
        (
            [_iv(REASONING, 0, 4), _iv(ACTING, 4, 10, reasoning=R0, reference=(0, 4))],
            "interval 0, field 'updated'",
        ),
        (
            [_iv(REASONING, 0, 4, updated=R0), _iv(ACTING, 4, 10, reasoning=R0, reference=(0, 40))],
            "interval 1, field 'reference'",
        ),
        (
            [_iv(REASONING, 0, 4, updated=R0), _iv(ACTING, 4, 10, reasoning=R0)],
            "interval 1, field 'reference'",
        ),
        ([_iv("thinking", 0, 10, updated=R0)], "interval 0, field 'kind'"),
        (
            [
                _iv(REASONING, 0, 4, updated=R0),
                _iv(ACTING, 4, 10, reasoning=R0, reference=(0, 4), updated=R0),
            ],
            "interval 1, field 'updated'",
        ),
        (
            [
                _iv(REASONING, 0, 4, updated=R0),
                _iv(ACTING, 4, 10, reasoning=R0, reference=(0, 4), outdated=R0),
            ],
            "outdated_reference",
        ),
        (
            [_iv(REASONING, 0, 0, updated=R0), _iv(ACTING, 0, 10, reasoning=R0, reference=(0, 4))],
            "interval 0, field 'end'",
        ),
        ([], "field 'intervals'"),
        (
            [
                _iv(REASONING, 0, 4, updated=R0, event="slip"),
                _iv(ACTING, 4, 10, reasoning=R0, reference=(0, 4)),
            ],
            "interval 0, field 'event'.*must be one of",
        ),
        (
            [
                _iv(REASONING, 0, 4, updated=R0, event="start"),
                _iv(ACTING, 4, 10, reasoning=R0, reference=(0, 4), event="failure"),
            ],
            "interval 1, field 'event'.*only reasoning intervals",
        ),
    ],
)
def test_validation_errors(intervals, match):
    with pytest.raises(AnnotationError, match="episode 5, " + match if "interval" in match else match):
        EpisodeAnnotation(intervals=tuple(intervals), **GOOD)


def test_unknown_fields_rejected():
    d = long_horizon_annotation(3, 60).to_dict()
    d["intervals"][2]["color"] = "red"
    with pytest.raises(AnnotationError, match="episode 3, interval 2, field 'color'"):
        EpisodeAnnotation.from_dict(d)
    d = long_horizon_annotation(3, 60).to_dict()
    d["extra"] = 1
    with pytest.raises(AnnotationError, match="episode 3, field 'extra'"):
        EpisodeAnnotation.from_dict(d)
    d = long_horizon_annotation(3, 60).to_dict()
    d["intervals"][1]["reasoning"]["mood"] = "x"
    with pytest.raises(AnnotationError, match="episode 3, interval 1, field 'reasoning'.*mood"):
        EpisodeAnnotation.from_dict(d)


def test_interval_at():
    ann = long_horizon_annotation(0, 60)
    for f in range(60):
        i, iv = ann.interval_at(f)
        assert iv.start <= f < iv.end and ann.intervals[i] is iv
    with pytest.raises(IndexError):
        ann.interval_at(60)


def test_jsonl_round_trip_and_error(tmp_path):
    anns = all_kinds()
    p = tmp_path / "a" / "annotations.jsonl"
    write_annotations_jsonl(p, anns)
    assert read_annotations_jsonl(p) == anns
    assert not [x for x in p.parent.iterdir() if x.name.endswith(".tmp")]
    p.write_text(p.read_text() + "{not json\n")
    with pytest.raises(ValueError, match=r"annotations.jsonl:6"):
        read_annotations_jsonl(p)


def test_events_round_trip_and_mark_the_retry():
    r1 = R0.with_(history=("a.",), next_step="b.")
    ann = EpisodeAnnotation(
        episode=0,
        num_frames=20,
        instruction="Do a, then b.",
        intervals=(
            Interval(REASONING, 0, 2, updated=R0, event="start"),
            Interval(ACTING, 2, 8, reasoning=R0, reference=(0, 2)),
            Interval(REASONING, 8, 10, reasoning=R0, updated=R0, reference=(0, 2), event="failure"),
            Interval(ACTING, 10, 15, reasoning=R0, reference=(8, 10)),
            Interval(REASONING, 15, 17, reasoning=R0, updated=r1, reference=(8, 10), event="subtask"),
            Interval(ACTING, 17, 20, reasoning=r1, reference=(15, 17)),
        ),
    )
    assert ann.to_dict()["intervals"][2]["event"] == "failure"
    assert EpisodeAnnotation.from_json(ann.to_json()) == ann
    assert ann.has_events and ann.after_failure() == (ann.intervals[3],)
    plain = long_horizon_annotation(0, 60)
    assert not plain.has_events and plain.after_failure() == ()
    assert "event" not in json.dumps(plain.to_dict())
