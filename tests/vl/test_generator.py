import json

import numpy as np
import pytest

from onetwovla.data import keys
from onetwovla.data.annotation import EpisodeAnnotation
from onetwovla.data.reasoning import ReasoningContent
from onetwovla.envs.base import OBJECT_DIM
from onetwovla.envs.catalogue import by_id, by_name
from onetwovla.vl.generator import (
    VLConfig,
    VLDataset,
    generate_sample,
    iter_samples,
    make_scene,
    write_vl_dataset,
)
from onetwovla.vl.text import GROUNDING_COUNTS

CFG = VLConfig(num_samples=24, image_size=32, seed=5, shard_size=10, interaction_fraction=0.5)


@pytest.fixture(scope="module")
def scene():
    s = make_scene(CFG)
    yield s
    s.close()


@pytest.fixture(scope="module")
def samples(scene):
    return list(iter_samples(CFG, scene=scene))


@pytest.fixture(scope="module")
def dataset(tmp_path_factory, samples):
    root = tmp_path_factory.mktemp("vl") / "data"
    summary = write_vl_dataset(root, CFG)
    return root, summary


def test_paper_proportions_by_default():
    cfg = VLConfig()
    assert cfg.num_samples == 16_000 and cfg.num_grounding == 6_000
    assert int(cfg.kinds().sum()) == 6_000
    assert GROUNDING_COUNTS == {"name": 2, "spatial": 5, "attribute": 5, "semantic": 5}


def test_kinds_and_pair_proportions(samples):
    kinds = [s.kind for s in samples]
    assert kinds.count("grounding") == CFG.num_grounding == 9
    for s in samples:
        if s.kind == "grounding":
            assert [s.text.types.count(t) for t in ("name", "spatial", "attribute", "semantic")] == [
                2,
                5,
                5,
                5,
            ]
            assert len({p.instruction for p in s.text.pairs}) == 17  # no repeated instruction
            for p in s.text.pairs:
                assert p.reasoning is None and p.updated.free_text.startswith("I need to pick up the ")
                named = p.updated.free_text[len("I need to pick up the ") :]
                assert any(named.startswith(n) for n in s.layout.names)  # the reasoning names a table object
        else:
            assert s.text.types in (("plan",), ("ask", "answer"))
            r = s.text.pairs[-1].updated
            assert r.plan and r.scene and r.next_step == r.plan[0]
    inter = [s for s in samples if s.text.interaction]
    assert 0 < len(inter) < len(samples) - CFG.num_grounding


def test_interaction_pairs_follow_plan_augmentation(samples):
    s = next(s for s in samples if s.text.interaction)
    ask, answer = s.text.pairs
    assert ask.updated.robot_question and ask.updated.history == ()
    assert answer.reasoning.human_answer and answer.reasoning.robot_question == ask.updated.robot_question
    chosen = answer.updated.plan[0][len("Pick up the ") : -1]
    assert chosen in s.layout.names and chosen in answer.reasoning.human_answer
    assert answer.updated.history and chosen in answer.updated.history[0]


def test_observation_rows_match_layout(samples):
    for s in samples[:8]:
        assert s.images.shape == (len(keys.CAMERAS), 32, 32, 3) and s.images.dtype == np.uint8
        assert s.objects.shape == (CFG.num_objects, OBJECT_DIM)
        n = len(s.layout.names)
        assert not s.objects[n:].any()  # rows past the objects on the table are empty
        for row, name in zip(s.objects[:n], s.layout.names):
            if row[keys.OBJ_VISIBLE] > 0:
                assert by_id(int(row[keys.OBJ_CATEGORY])).name == name
                np.testing.assert_allclose(row[2:4], s.layout.position_of(name)[:2], atol=1e-5)
            else:
                assert not row.any()
        assert all(by_name(n).split != "unseen" for n in s.layout.names)


def test_deterministic_from_seed(scene, samples):
    again = generate_sample(CFG, 7, scene)
    ref = samples[7]
    assert np.array_equal(again.images, ref.images) and np.array_equal(again.objects, ref.objects)
    assert again.text == ref.text and again.layout == ref.layout
    other = generate_sample(VLConfig(**{**CFG.to_dict(), "seed": 6, "augment": CFG.augment}), 7, scene)
    assert other.layout != ref.layout


def test_shards_round_trip_and_validate(dataset, samples):
    root, summary = dataset
    assert summary["samples"] == 24 and summary["kinds"]["grounding"] == 9
    assert summary["pair_types"]["spatial"] == 45
    ds = VLDataset(root)
    assert len(ds.shards) == 3
    a = ds.arrays()
    assert np.array_equal(a["images"][13], samples[13].images)
    assert [r["index"] for r in ds.records] == list(range(24))
    for ann, s in zip(ds.annotations, samples):
        assert isinstance(ann, EpisodeAnnotation) and ann.vision_language and ann.num_frames == 1
        assert ann == s.annotation()
    src = ds.source()
    assert src.images.shape == (24, 2, 32, 32, 3) and src.proprio is None
    assert any("I need to pick up" in t for t in ds.texts())


def test_resume_rewrites_only_missing_shards(dataset):
    root, _ = dataset
    shard = root / "shard-00001.safetensors"
    before = shard.read_bytes()
    (root / "shard-00001.jsonl").unlink()
    summary = write_vl_dataset(root, CFG)
    assert summary["written"] == 10 and summary["skipped"] == 14
    assert shard.read_bytes() == before
    with pytest.raises(ValueError, match="another config"):
        write_vl_dataset(root, VLConfig(num_samples=3, image_size=32))


def test_bad_inputs(tmp_path):
    with pytest.raises(ValueError, match="num_samples"):
        VLConfig(num_samples=0)
    with pytest.raises(ValueError, match="unknown VLConfig"):
        VLConfig.from_dict({"bogus": 1})
    with pytest.raises(FileNotFoundError, match="meta.json"):
        VLDataset(tmp_path)
    (tmp_path / "meta.json").write_text(json.dumps({"format": "other"}))
    with pytest.raises(ValueError, match="format"):
        VLDataset(tmp_path)


def test_reasoning_texts_parse_back(samples):
    for s in samples:
        for p in s.text.pairs:
            res = ReasoningContent.parse(p.updated.render(), required=())
            assert res.ok and res.content == p.updated


def test_cli_writes_and_resumes(tmp_path):
    from onetwovla.cli.synth_vl import SynthVLConfig, run

    cfg = SynthVLConfig(root=str(tmp_path / "vl"), num_samples=6, image_size=16, shard_size=4)
    first = run(cfg)
    assert first["samples"] == 6 and first["written"] == 6 and first["kinds"]["grounding"] == 2
    again = run(cfg)
    assert again["written"] == 0 and again["skipped"] == 6
    with pytest.raises(ValueError, match="merge_with"):
        run(
            SynthVLConfig(
                root=str(tmp_path / "vl"),
                num_samples=6,
                image_size=16,
                shard_size=4,
                merged=str(tmp_path / "m"),
            )
        )
