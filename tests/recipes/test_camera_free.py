"""Datasets without camera frames (``onetwovla-collect cameras=false``, the main job's default in
object mode): the same episodes as with cameras, read without decoding frames, trained and
evaluated with object tokens; a pixel model refuses them by name."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from recipe_helpers import TINY, collect_hotpot, compose

from onetwovla.data import keys
from onetwovla.data.samples import FrameSource
from onetwovla.data.storage import DemoDataset


@pytest.fixture(scope="module")
def camera_free_dataset(tmp_path_factory):
    """The ``hotpot_dataset`` episodes (same task, seed and variants), collected without cameras."""
    root = tmp_path_factory.mktemp("data") / "hotpot_nocam"
    summary = collect_hotpot(root, cameras=False)
    assert summary["episodes"] == 2 and summary["rollout_s_per_step"] > 0
    return root


def test_the_same_episodes_without_frames(hotpot_dataset, camera_free_dataset):
    with_cams, without = (
        DemoDataset(hotpot_dataset, cache=False),
        DemoDataset(camera_free_dataset, cache=False),
    )
    assert with_cams.cameras == keys.CAMERAS and without.cameras == ()
    assert not any(k.startswith("observation.images") for k in without.features)
    a, b = with_cams.arrays(), without.arrays()
    assert sorted(k for k in a if not k.startswith("images.")) == sorted(b)
    for k in b:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    assert [x.to_json() for x in with_cams.annotations] == [x.to_json() for x in without.annotations]
    src = FrameSource.from_dataset(camera_free_dataset)
    assert src.images is None and len(src) == len(b["action"]) and src.objects.shape[1:] == (12, 23)
    ep = without.episode(1)
    assert ep.images == {} and len(ep.action) == ep.annotation.num_frames


def test_frames_are_left_undecoded_when_not_asked_for(hotpot_dataset, tmp_path):
    cache = tmp_path / "cache"
    ds = DemoDataset(hotpot_dataset, cache_dir=cache)
    part = ds.arrays(images=False)
    assert not any(k.startswith("images.") for k in part)
    assert not cache.exists()  # a partial read writes no cache the full read would then trust
    assert ds.episode_bounds().shape == (2, 2)
    full = ds.arrays()
    assert full["images.base"].shape[1:] == (64, 64, 3) and (cache / ds._key() / "done").is_file()
    for k in part:
        np.testing.assert_array_equal(part[k], full[k], err_msg=k)
    src = FrameSource.from_dataset(DemoDataset(hotpot_dataset, cache_dir=tmp_path / "c2"), images=False)
    assert src.images is None and len(src) == len(full["action"])


def test_object_token_methods_train_and_evaluate_without_frames(camera_free_dataset, tmp_path):
    from onetwovla.data.samples import TrainingSampler
    from onetwovla.eval.recipe import evaluate_from_recipe
    from onetwovla.train.recipe import train_from_recipe

    torch.set_num_threads(1)
    seen = []
    real = TrainingSampler.sample

    def sample(self, batch_size):
        b = real(self, batch_size)
        seen.append(set(b.keys()))
        return b

    evals = ["eval.videos=1"]  # after TINY's: the later override wins
    for method in ("onetwovla", "flat"):
        cfg = compose(
            [f"method={method}", f"root={tmp_path}", f"task.dataset={camera_free_dataset}", *TINY, *evals]
        )
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(TrainingSampler, "sample", sample)
            res = train_from_recipe(cfg)
        assert res.step == 2
        summary, results, paths = evaluate_from_recipe(cfg)
        assert results[0].steps == 12 and Path(results[0].video).is_file()  # the eval env still renders
        assert json.loads(paths["json"].read_text())["summaries"][method]["Hotpot"]["episodes"] == 1
    assert seen and all(keys.IMAGES not in k and keys.REF_IMAGES not in k for k in seen)
    assert all(keys.OBJECTS in k for k in seen)


def test_a_pixel_model_refuses_a_dataset_without_frames(camera_free_dataset, tmp_path):
    from onetwovla.train.recipe import train_from_recipe

    cfg = compose(
        [
            "method=flat",
            f"root={tmp_path}",
            f"task.dataset={camera_free_dataset}",
            "model.size=tiny_pixels",
            *TINY,
        ]
    )
    with pytest.raises(ValueError, match=r"reads camera frames.*cameras=true"):
        train_from_recipe(cfg)


def test_main_job_stores_frames_only_for_pixel_models():
    from onetwovla.cli._jobs import store_cameras

    assert compose(["root=/m"], name="main")["collect"]["cameras"] == "auto"
    assert store_cameras("auto", "tiny") is False
    assert store_cameras("auto", "tiny_pixels") is True
    assert store_cameras(True, "tiny") is True and store_cameras(False, "tiny_pixels") is False
    with pytest.raises(ValueError, match="cameras must be"):
        store_cameras("sometimes", "tiny")
    assert compose(["root=/m"], name="reproduce")["collect_cameras"] == "auto"
    with pytest.raises(ValueError, match="collect_cameras must be"):
        store_cameras("sometimes", "tiny", "collect_cameras")


def test_a_dataset_with_frames_resumes_with_them(tmp_path):
    """Frames serve an object-token model too: asking for none on a dataset that has them (an older
    study resumed) goes on with frames instead of refusing the dataset."""
    root = tmp_path / "hotpot"
    assert collect_hotpot(root, episodes=1)["cameras"] is True
    summary = collect_hotpot(root, cameras=False)
    assert summary["cameras"] is True and summary["episodes"] == 2 and summary["new_episodes"] == 1
    assert json.loads((root / "collect.json").read_text())["cameras"] is True
    ds = DemoDataset(root, cache=False)
    assert ds.cameras == keys.CAMERAS
    arrays = ds.arrays()
    assert arrays["images.base"].shape[0] == len(arrays["action"])
    # the other way round is a real change of settings: refused, naming the folder
    bare = tmp_path / "bare"
    collect_hotpot(bare, episodes=1, cameras=False)
    with pytest.raises(ValueError, match="collected with other settings"):
        collect_hotpot(bare)


def test_a_source_needs_some_frames():
    with pytest.raises(ValueError, match="no frames"):
        FrameSource("empty", None, [], np.zeros((0, 2), np.int64))
    with pytest.raises(ValueError, match="action has 3 rows, objects 4"):
        FrameSource(
            "short",
            None,
            [],
            np.zeros((0, 2), np.int64),
            np.zeros((4, 2, 3)),
            np.zeros((4, 7)),
            np.zeros((3, 7)),
        )
