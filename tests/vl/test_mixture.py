"""Co-training mixture (paper Sec. 3.3, OneTwoVLA-VL): synthetic vision-language samples enter the
training sampler as their own source and make up ``vl_ratio`` of every batch."""

import numpy as np
import pytest
import torch

from onetwovla.data import keys
from onetwovla.data.samples import FrameSource, SampleConfig, TrainingSampler
from onetwovla.data.supervision import Case
from onetwovla.data.synthetic import grounding_annotation, long_horizon_annotation, random_frames
from onetwovla.data.tokenizer import OneTwoTokenizer
from onetwovla.envs.base import OBJECT_DIM
from onetwovla.vl.generator import VLConfig, VLDataset, write_vl_dataset

SIZE = 16


@pytest.fixture(scope="module")
def vl(tmp_path_factory):
    root = tmp_path_factory.mktemp("vlmix") / "vl"
    write_vl_dataset(root, VLConfig(num_samples=20, image_size=SIZE, seed=2, shard_size=20))
    return VLDataset(root)


@pytest.fixture(scope="module")
def sampler(vl):
    anns = [long_horizon_annotation(0, 60), grounding_annotation(1, 30)]
    rng = np.random.default_rng(0)
    eps = [
        random_frames(a.num_frames, rng, image_size=SIZE, max_objects=12, object_dim=OBJECT_DIM) for a in anns
    ]
    for e in eps:
        e["objects"][:, :, 0] = 1.0
    robot = FrameSource.from_episodes("robot", eps, anns)
    corpus = [
        *vl.texts(),
        *(iv.updated.render() for a in anns for iv in a.intervals if iv.updated is not None),
        *(a.instruction for a in anns),
    ]
    tok = OneTwoTokenizer.build(corpus, vocab_size=600)
    cfg = SampleConfig(vl_ratio=0.3, seed=1, max_prefix_len=384, max_suffix_len=384)
    return TrainingSampler([robot, vl.source()], tok, cfg)


def test_mixture_ratio_holds_in_batches(sampler):
    n_vl = n = 0
    for _ in range(8):
        batch = sampler.sample(128)
        is_vl = batch[keys.EPISODE] == -1
        n_vl += int(is_vl.sum())
        n += len(is_vl)
        assert torch.all(batch[keys.CASE][is_vl] == int(Case.VISION_LANGUAGE))
    share = n_vl / n
    # binomial(1024, 0.3): sd = 0.0143; 4 sd
    assert abs(share - 0.3) < 0.06, share


def test_vision_language_samples_supervise_reasoning_only(sampler):
    batch = sampler.sample(64)
    vl = batch[keys.EPISODE] == -1
    assert vl.any() and (~vl).any()
    assert torch.all(batch[keys.DECISION][vl] == keys.BOR)
    assert not batch[keys.ACTION_MASK][vl].any()
    assert torch.all(batch[keys.ACTION_IS_PAD][vl])
    assert torch.all(batch[keys.REASONING_MASK][vl].sum(1) > 0)
    # the object rows of synthetic images reach the batch (CPU object mode co-trains on them)
    assert torch.all(batch[keys.OBJECTS][vl][:, :, keys.OBJ_CATEGORY].amax(1) >= 1)
    assert batch[keys.IMAGES].shape[1:] == (2, 3, SIZE, SIZE)
