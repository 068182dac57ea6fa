from dataclasses import replace

import numpy as np
import pytest
import torch
from torchrl.data import LazyMemmapStorage

from onetwovla.data import keys
from onetwovla.data.samples import (
    FrameSource,
    SampleConfig,
    TrainingSampler,
    compute_stats,
    stats_from_json,
    stats_to_json,
)
from onetwovla.data.supervision import Case, SupervisionConfig
from onetwovla.data.synthetic import grounding_annotation, long_horizon_annotation, vision_language_annotation
from onetwovla.data.tokenizer import OneTwoTokenizer

H = 8
ANNS = [
    long_horizon_annotation(0, 60),
    long_horizon_annotation(1, 48, "question"),
    grounding_annotation(2, 30),
]


def _episode(n, ep, k=3, d_obj=5, robot=True):
    """Arrays whose values encode (episode, frame): proprio[t] = t, action[t] = 1000 * ep + t,
    image pixel = (t + 50 * camera) % 256, object feature col 2 = t."""
    t = np.arange(n, dtype=np.float32)
    images = np.zeros((n, 2, H, H, 3), np.uint8)
    for c in range(2):
        images[:, c] = ((np.arange(n) + 50 * c) % 256).astype(np.uint8)[:, None, None, None]
    objects = np.zeros((n, k, d_obj), np.float32)
    objects[:, :, 0] = np.arange(1, k + 1)
    objects[:, :, 1] = 1.0
    objects[:, :, 2] = t[:, None]
    out = {"images": images, "objects": objects}
    if robot:
        out["proprio"] = np.repeat(t[:, None], 7, axis=1)
        out["action"] = np.repeat((1000 * ep + t)[:, None], 7, axis=1)
    return out


@pytest.fixture(scope="module")
def tok():
    corpus = [a.intervals[i].updated.render() for a in ANNS[:2] for i in (0, 2)] + [
        a.instruction for a in ANNS
    ]
    return OneTwoTokenizer.build(corpus, vocab_size=500)


@pytest.fixture(scope="module")
def robot_source():
    return FrameSource.from_episodes("robot", [_episode(a.num_frames, a.episode) for a in ANNS], ANNS)


@pytest.fixture(scope="module")
def vl_source():
    anns = [vision_language_annotation(0, 4), vision_language_annotation(1, 3)]
    return FrameSource.from_episodes("vl", [_episode(a.num_frames, 0, k=2, robot=False) for a in anns], anns)


def test_batch_schema(tok, robot_source):
    s = TrainingSampler([robot_source], tok, SampleConfig(action_horizon=6, seed=0))
    assert isinstance(s.buffer.storage, LazyMemmapStorage) and len(s) == 138
    b = s.sample(32)
    expected = {
        keys.IMAGES: (torch.uint8, (32, 2, 3, H, H)),
        keys.REF_IMAGES: (torch.uint8, (32, 2, 3, H, H)),
        keys.OBJECTS: (torch.float32, (32, 3, 5)),
        keys.REF_OBJECTS: (torch.float32, (32, 3, 5)),
        keys.STATE: (torch.float32, (32, 3, 7)),
        keys.ACTION: (torch.float32, (32, 6, 7)),
        keys.ACTION_IS_PAD: (torch.bool, (32, 6)),
    }
    for k, (dtype, shape) in expected.items():
        assert b[k].dtype == dtype and tuple(b[k].shape) == shape, k
    for k in (*keys.TEXT_KEYS, keys.REASONING_MASK):
        assert b[k].shape[0] == 32 and b[k].ndim == 2
    for k in (keys.DECISION, keys.CASE, keys.EPISODE, keys.FRAME, keys.SOURCE):
        assert b[k].dtype == torch.int64 and b[k].shape == (32,)
    for k in (keys.ACTION_MASK, keys.ACTION_FROZEN, keys.STATE_HISTORY_DROPPED, keys.STATE_IS_PAD):
        assert b[k].dtype == torch.bool
    assert not b[keys.STATE_IS_PAD].any()


def test_full_history_without_the_reference_floor(tok, robot_source):
    sup = SupervisionConfig(history_floor_at_reference=False, drop_state_history=0.0)
    cfg = SampleConfig(action_horizon=8, seed=3, supervision=sup)
    b = TrainingSampler([robot_source], tok, cfg).sample(256)
    acting = 0
    for i in range(256):
        t, ref = int(b[keys.FRAME][i]), int(b[keys.REF_IMAGES][i, 0, 0, 0, 0])
        if Case(int(b[keys.CASE][i])) in (Case.ACT_FRESH, Case.ACT_FINAL):
            assert b[keys.STATE][i, :, 0].tolist() == [max(t - 5, 0), max(t - 1, 0), t]
            acting += ref > max(t - 5, 0)  # a sample the default rule would have cut
    assert acting > 0


TEXT_CASES = (Case.REASON, Case.FIRST_REASON, Case.QUESTION_ASK, Case.QUESTION_REASON, Case.CONFIRM)


@pytest.mark.parametrize("confirm", [0.0, 0.3])
def test_values_follow_the_rules(tok, robot_source, confirm):
    cfg = SampleConfig(action_horizon=8, seed=3, supervision=SupervisionConfig(confirm_reasoning=confirm))
    s = TrainingSampler([robot_source], tok, cfg)
    seen = set()
    for _ in range(4):
        b = s.sample(64)
        for i in range(64):
            ep, t = int(b[keys.EPISODE][i]), int(b[keys.FRAME][i])
            ann = ANNS[ep]
            n = ann.num_frames
            # images / objects at t
            assert (
                int(b[keys.IMAGES][i, 0, 0, 0, 0]) == t % 256
                and int(b[keys.IMAGES][i, 1, 0, 0, 0]) == (t + 50) % 256
            )
            assert float(b[keys.OBJECTS][i, 0, 2]) == t
            ref = int(b[keys.REF_IMAGES][i, 0, 0, 0, 0])
            assert float(b[keys.REF_OBJECTS][i, 0, 2]) == ref
            case = Case(int(b[keys.CASE][i]))
            seen.add(case)
            _, iv = ann.interval_at(t)
            if case in (Case.ACT_FRESH, Case.ACT_FINAL, Case.QUESTION_ACT, Case.GROUNDING_ACT):
                assert iv.start <= ref <= t
            elif case in (Case.FIRST_REASON, Case.QUESTION_ASK, Case.QUESTION_WAIT, Case.QUESTION_REASON):
                assert ref == t
            elif case == Case.OUTDATED_BOR:
                assert iv.outdated_reference[0] <= ref < iv.outdated_reference[1]
            elif iv.reference is not None:
                assert iv.reference[0] <= ref < iv.reference[1]
            # proprio history (values are frame numbers)
            st = b[keys.STATE][i, :, 0].tolist()
            assert st[-1] == t and st == sorted(st)
            if bool(b[keys.STATE_HISTORY_DROPPED][i]):
                assert st == [t, t, t]
            else:
                assert st[0] >= t - 5 and st[1] >= t - 1 and st[0] >= min(ref, t)
            # action chunk
            a = b[keys.ACTION][i, :, 0].tolist()
            pad = b[keys.ACTION_IS_PAD][i].tolist()
            assert pad == [t + k >= n for k in range(8)]
            if bool(b[keys.ACTION_FROZEN][i]):
                assert a == [1000 * ep + t] * 8
            else:
                assert a == [1000 * ep + min(t + k, n - 1) for k in range(8)]
            # text
            pm = b[keys.PREFIX_MASK][i]
            npre = int(pm.sum())
            assert (
                b[keys.PREFIX_TOKENS][i, 0] == tok.bos_id and b[keys.PREFIX_TOKENS][i, npre - 1] == tok.eop_id
            )
            assert not pm[npre:].any()
            d = int(b[keys.DECISION][i])
            first = int(b[keys.SUFFIX_TOKENS][i, 0])
            assert first == (tok.bor_id if d == keys.BOR or case == Case.CONFIRM else tok.boa_id)
            rmask = b[keys.REASONING_MASK][i]
            assert not rmask[0]
            if case in TEXT_CASES:
                nsuf = int(b[keys.SUFFIX_MASK][i].sum())
                assert b[keys.SUFFIX_TOKENS][i, nsuf - 1] == tok.eos_id and rmask[1:nsuf].all()
                assert not b[keys.ACTION_MASK][i]
            else:
                assert not rmask.any()
            if case == Case.ACT_STALE:
                assert d == keys.IGNORE and b[keys.ACTION_MASK][i]
            if case == Case.OUTDATED_BOR:
                assert d == keys.BOR and not b[keys.ACTION_MASK][i] and int(b[keys.SUFFIX_MASK][i].sum()) == 1
            if case == Case.CONFIRM:
                assert d == keys.IGNORE and iv.kind == "acting"
                assert tok.decode(b[keys.SUFFIX_TOKENS][i, 1 : nsuf - 1].tolist()) == iv.reasoning.render()
    assert (Case.CONFIRM in seen) == (confirm > 0)


def test_prefix_text_decodes(tok, robot_source):
    s = TrainingSampler([robot_source], tok, SampleConfig(seed=1))
    b = s.sample(16)
    for i in range(16):
        text = tok.decode(b[keys.PREFIX_TOKENS][i].tolist())
        assert text.startswith("Instruction: ")


def test_prefix_without_scene_description(tok, robot_source):
    texts = {
        keep: [
            tok.decode(b[keys.PREFIX_TOKENS][i].tolist())
            for b in [
                TrainingSampler([robot_source], tok, SampleConfig(seed=1, context_scene=keep)).sample(32)
            ]
            for i in range(32)
        ]
        for keep in (True, False)
    }
    assert any("Scene description" in t for t in texts[True])
    assert not any("Scene description" in t for t in texts[False])
    assert any("Now I need to" in t for t in texts[False])  # the rest of R stays


def test_deterministic(tok, robot_source, vl_source):
    cfg = SampleConfig(seed=7, vl_ratio=0.3)
    a = TrainingSampler([robot_source, vl_source], tok, cfg).sample(40)
    b = TrainingSampler([robot_source, vl_source], tok, cfg).sample(40)
    for k in a.keys():
        assert torch.equal(a[k], b[k]), k
    c = TrainingSampler([robot_source, vl_source], tok, SampleConfig(seed=8, vl_ratio=0.3)).sample(40)
    assert not torch.equal(a[keys.FRAME], c[keys.FRAME])


def test_vision_language_mixture(tok, robot_source, vl_source):
    s = TrainingSampler([robot_source, vl_source], tok, SampleConfig(seed=2, vl_ratio=0.25))
    assert s.num_vl_frames == 7 and s.num_robot_frames == 138
    b = s.sample(2000)
    vl = b[keys.EPISODE] == -1
    n = int(vl.sum())
    assert abs(n - 500) <= 4.5 * np.sqrt(2000 * 0.25 * 0.75)
    assert (b[keys.CASE][vl] == Case.VISION_LANGUAGE).all() and (b[keys.DECISION][vl] == keys.BOR).all()
    assert b[keys.ACTION_IS_PAD][vl].all() and not b[keys.ACTION_MASK][vl].any()
    assert (b[keys.STATE][vl] == 0).all() and (b[keys.ACTION][vl] == 0).all()
    assert torch.equal(b[keys.STATE_IS_PAD], vl)  # the model masks their prefix state token
    assert (b[keys.SOURCE][vl] == 1).all()
    # object rows of the smaller source are zero-padded to the largest K
    assert (b[keys.OBJECTS][vl][:, 2] == 0).all()
    assert b[keys.REASONING_MASK][vl].any(dim=1).all()
    only_vl = TrainingSampler([vl_source], tok, SampleConfig(vl_ratio=1.0)).sample(8)
    assert (only_vl[keys.EPISODE] == -1).all()
    with pytest.raises(ValueError, match="no vision-language frames"):
        TrainingSampler([robot_source], tok, SampleConfig(vl_ratio=0.5))


def test_baseline_modes(tok, robot_source):
    for mode in ("instruction", "next_step"):
        cfg = SampleConfig(seed=0, supervision=SupervisionConfig(prefix_mode=mode))
        b = TrainingSampler([robot_source], tok, cfg).sample(64)
        assert (b[keys.DECISION] == keys.IGNORE).all() and b[keys.ACTION_MASK].all()
        assert not b[keys.REASONING_MASK].any() and not b[keys.STATE_HISTORY_DROPPED].any()
        texts = {tok.decode(b[keys.PREFIX_TOKENS][i].tolist()) for i in range(64)}
        if mode == "instruction":
            assert not any("Scene description" in t or "Now I need to" in t for t in texts)
        else:
            assert any("Now I need to:" in t for t in texts) and not any(
                "Scene description" in t for t in texts
            )


def test_stats(tok, robot_source, vl_source):
    s = TrainingSampler([robot_source, vl_source], tok, SampleConfig(vl_ratio=0.1))
    st = s.stats()
    allp = robot_source.proprio
    np.testing.assert_allclose(st[keys.STATE]["mean"], allp.mean(0), rtol=1e-6)
    np.testing.assert_allclose(st[keys.STATE]["q99"], np.quantile(allp, 0.99, axis=0), rtol=1e-6)
    np.testing.assert_allclose(st[keys.ACTION]["std"], robot_source.action.std(0), rtol=1e-5)
    if robot_source.objects is not None:  # object features: visible rows of robot frames only
        rows = robot_source.objects.reshape(-1, robot_source.objects.shape[-1])
        vis = rows[rows[:, keys.OBJ_VISIBLE] > 0.5, keys.OBJ_FEATURES :]
        np.testing.assert_allclose(st[keys.OBJECTS]["mean"], vis.mean(0), rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(st[keys.OBJECTS]["std"], vis.std(0), rtol=1e-5, atol=1e-6)
        # and per category (object_category_norm)
        seen = rows[rows[:, keys.OBJ_VISIBLE] > 0.5]
        cats = np.rint(seen[:, keys.OBJ_CATEGORY]).astype(int)
        assert st[keys.OBJECTS]["category_ids"].tolist() == sorted(set(cats.tolist()) - {0})
        for i, c in enumerate(st[keys.OBJECTS]["category_ids"]):
            f = seen[cats == c, keys.OBJ_FEATURES :]
            np.testing.assert_allclose(st[keys.OBJECTS]["category_mean"][i], f.mean(0), rtol=1e-5, atol=1e-6)
            np.testing.assert_allclose(st[keys.OBJECTS]["category_std"][i], f.std(0), rtol=1e-5, atol=1e-6)
    back = stats_from_json(stats_to_json(st))
    for k in st:
        for name in st[k]:
            np.testing.assert_array_equal(back[k][name], st[k][name])
    assert set(compute_stats(np.zeros((3, 2)))) == {"mean", "std", "min", "max", "q01", "q99"}


def test_bad_sources():
    with pytest.raises(ValueError, match="annotation has"):
        FrameSource.from_episodes("x", [_episode(10, 0)], [long_horizon_annotation(0, 60)])
    with pytest.raises(ValueError, match="needs proprio and action"):
        FrameSource.from_episodes("x", [_episode(60, 0, robot=False)], [long_horizon_annotation(0, 60)])
    with pytest.raises(ValueError, match="state_offsets"):
        SampleConfig(state_offsets=(1, 5, 0))


def test_subset(robot_source):
    sub = robot_source.subset([2, 0], name="part")
    assert [a.episode for a in sub.annotations] == [2, 0] and len(sub) == 90
    np.testing.assert_array_equal(sub.action[:30, 0], 2000 + np.arange(30))
    assert sub.bounds.tolist() == [[0, 30], [30, 90]]


def _in_reasoning(ep: int, t: int) -> bool:
    return any(iv.is_reasoning and iv.start <= t < iv.end for iv in ANNS[ep].intervals)


@pytest.mark.parametrize("weight", [1.0, 4.0])
def test_reasoning_frames_are_drawn_with_their_weight(tok, robot_source, weight):
    n_reason = sum(_in_reasoning(a.episode, t) for a in ANNS for t in range(a.num_frames))
    n_all = sum(a.num_frames for a in ANNS)
    expected = weight * n_reason / (weight * n_reason + n_all - n_reason)
    s = TrainingSampler([robot_source], tok, SampleConfig(seed=5, reasoning_frame_weight=weight))
    drawn = [s.sample(500) for _ in range(8)]
    hits = [_in_reasoning(int(b[keys.EPISODE][i]), int(b[keys.FRAME][i])) for b in drawn for i in range(500)]
    share, sd = float(np.mean(hits)), (expected * (1 - expected) / len(hits)) ** 0.5
    assert 0 < n_reason < n_all and abs(share - expected) < 4 * sd, (share, expected)


def test_act_after_reasoning_starts_the_chunks_of_reasoning_frames_at_the_interval_end(tok, robot_source):
    """Frames inside a reasoning interval (not the episode's last) that act on its reasoning get the
    chunk from the interval's end; those acting on the stale R, every other frame and frozen chunks
    keep their own."""
    s = TrainingSampler([robot_source], tok, SampleConfig(action_horizon=8, seed=2, act_after_reasoning=True))
    shifted = kept = 0
    for b in (s.sample(256) for _ in range(4)):
        for i in range(256):
            ep, t = int(b[keys.EPISODE][i]), int(b[keys.FRAME][i])
            n = ANNS[ep].num_frames
            _, iv = ANNS[ep].interval_at(t)
            waits = int(b[keys.CASE][i]) in (Case.ACT_STALE, Case.INTERVENTION_BEFORE)
            start = iv.end if iv.is_reasoning and iv.end < n and not waits else t
            a = b[keys.ACTION][i, :, 0].tolist()
            pad = b[keys.ACTION_IS_PAD][i].tolist()
            if bool(b[keys.ACTION_FROZEN][i]):
                assert a == [1000 * ep + t] * 8
                continue
            assert a == [1000 * ep + min(start + k, n - 1) for k in range(8)], (ep, t, iv)
            assert pad == [start + k >= n for k in range(8)]
            shifted += start != t
            kept += iv.is_reasoning and waits
    assert shifted > 0 and kept > 0
    # off (the default): the frame's own next actions, inside reasoning intervals too
    b = TrainingSampler([robot_source], tok, SampleConfig(action_horizon=8, seed=2)).sample(256)
    for i in range(256):
        ep, t = int(b[keys.EPISODE][i]), int(b[keys.FRAME][i])
        if not bool(b[keys.ACTION_FROZEN][i]):
            assert int(b[keys.ACTION][i, 0, 0]) == 1000 * ep + t


def test_reasoning_frame_weight_must_be_positive():
    with pytest.raises(ValueError, match="reasoning_frame_weight"):
        SampleConfig(reasoning_frame_weight=0.0)


def _with_failure(ann):
    """``ann`` with its reasoning intervals' events recorded, the second one a failure."""
    ivs, n = [], 0
    for iv in ann.intervals:
        if iv.is_reasoning:
            iv = replace(iv, event=("start", "failure")[n] if n < 2 else "subtask")
            n += 1
        ivs.append(iv)
    return replace(ann, intervals=tuple(ivs))


@pytest.mark.parametrize("weight", [1.0, 5.0])
def test_frames_after_a_failure_are_drawn_with_their_weight(tok, weight):
    anns = [_with_failure(long_horizon_annotation(0, 60)), long_horizon_annotation(1, 48)]
    retry = {(0, t) for iv in anns[0].after_failure() for t in range(iv.start, iv.end)}
    assert len(anns[0].after_failure()) == 1 and not anns[1].after_failure()
    src = FrameSource.from_episodes("robot", [_episode(a.num_frames, a.episode) for a in anns], anns)
    n_all = sum(a.num_frames for a in anns)
    expected = weight * len(retry) / (weight * len(retry) + n_all - len(retry))
    s = TrainingSampler([src], tok, SampleConfig(seed=3, failure_frame_weight=weight))
    drawn = [s.sample(500) for _ in range(8)]
    hits = [(int(b[keys.EPISODE][i]), int(b[keys.FRAME][i])) in retry for b in drawn for i in range(500)]
    share, sd = float(np.mean(hits)), (expected * (1 - expected) / len(hits)) ** 0.5
    assert abs(share - expected) < 4 * sd, (share, expected)


def test_failure_frame_weight_needs_recorded_events(tok, robot_source):
    with pytest.raises(ValueError, match="source 'robot': failure_frame_weight=3.0 needs"):
        TrainingSampler([robot_source], tok, SampleConfig(failure_frame_weight=3.0))
    with pytest.raises(ValueError, match="failure_frame_weight"):
        SampleConfig(failure_frame_weight=-1.0)
