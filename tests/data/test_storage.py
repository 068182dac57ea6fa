import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from onetwovla.data import storage
from onetwovla.data.annotation import AnnotationError
from onetwovla.data.synthetic import grounding_annotation, long_horizon_annotation, random_frames

FEATS = dict(image_size=16, max_objects=2, object_dim=4)


def _arrays(n, seed):
    return random_frames(n, np.random.default_rng(seed), image_size=16, max_objects=2, object_dim=4)


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    root = tmp_path_factory.mktemp("ds") / "demo"
    eps = [
        (_arrays(20, 0), long_horizon_annotation(0, 20)),
        (_arrays(12, 1), grounding_annotation(5, 12)),
        (_arrays(9, 2), None),
    ]
    with storage.DemoWriter.create(root, storage.demo_features(**FEATS), commit_every=2) as w:
        for arr, ann in eps:
            w.add_episode(arr, ann, task=None if ann else "Wave.")
    return root, eps


def test_write_read_round_trip(written):
    root, eps = written
    ds = storage.DemoDataset(root)
    assert ds.num_episodes == 3 and ds.num_frames == 41 and ds.cameras == ("base", "wrist")
    for i, (arr, ann) in enumerate(eps):
        e = ds.episode(i)
        np.testing.assert_array_equal(e.images["base"], arr["images"][:, 0])
        np.testing.assert_array_equal(e.images["wrist"], arr["images"][:, 1])
        np.testing.assert_array_equal(e.proprio, arr["proprio"])
        np.testing.assert_array_equal(e.action, arr["action"])
        np.testing.assert_array_equal(e.objects, arr["objects"])
        if ann is not None:
            assert e.annotation.intervals == ann.intervals and e.annotation.episode == i
            assert e.task == ann.instruction
        else:
            assert e.task == "Wave." and e.annotation.intervals[0].kind == "acting"
    # cached arrays are reused and identical
    ds2 = storage.DemoDataset(root)
    a2 = ds2.arrays()
    assert isinstance(a2["proprio"], np.memmap)
    np.testing.assert_array_equal(a2["images.base"], ds.arrays()["images.base"])


def test_a_cache_another_process_places_first_is_kept(written, tmp_path, monkeypatch):
    import os
    import shutil

    root = tmp_path / "demo"
    shutil.copytree(written[0], root)
    ds = storage.DemoDataset(root)
    cdir = ds._cache_dir / ds._key()
    shutil.rmtree(cdir, ignore_errors=True)
    real_replace, raced = os.replace, []

    def racing(src, dst):  # another reader of the same dataset finishes its cache first
        if not raced:
            raced.append(True)
            storage.DemoDataset(root).arrays()
        return real_replace(src, dst)

    monkeypatch.setattr(storage.os, "replace", racing)
    got = ds.arrays()
    assert raced and (cdir / "done").exists()
    assert not list(cdir.parent.glob(".tmp-*"))  # this reader's copy was dropped
    np.testing.assert_array_equal(got["proprio"], storage.DemoDataset(root).arrays()["proprio"])


def test_plain_lerobot_opens_it(written):
    root, eps = written
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("local/onetwovla", root=root)
    assert ds.num_episodes == 3 and len(ds) == 41
    item = ds[20]
    assert tuple(item["observation.images.base"].shape) == (3, 16, 16)
    np.testing.assert_allclose(item["observation.proprio"].numpy(), eps[1][0]["proprio"][0])
    assert item["task"] == eps[1][1].instruction


def test_bad_input_errors(tmp_path):
    w = storage.DemoWriter.create(tmp_path / "d", storage.demo_features(**FEATS))
    with pytest.raises(AnnotationError, match="episode 0, field 'num_frames'"):
        w.add_episode(_arrays(10, 0), long_horizon_annotation(0, 20))
    with pytest.raises(ValueError, match="action has 3 frames"):
        arr = _arrays(10, 0)
        arr["action"] = arr["action"][:3]
        w.add_episode(arr, None, task="x")
    w.close()
    with pytest.raises(FileExistsError):
        storage.DemoWriter.create(tmp_path / "d", storage.demo_features(**FEATS))
    with pytest.raises(FileNotFoundError, match="info.json"):
        storage.DemoDataset(tmp_path / "nothing")


def _run_child(root: Path, mode: str) -> None:
    child = Path(__file__).with_name("_writer_child.py")
    proc = subprocess.Popen([sys.executable, str(child), str(root), mode], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "READY"
        if mode != "mid_commit":
            proc.kill()
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -9


@pytest.mark.parametrize("mode", ["mid_episode", "mid_commit"])
def test_killed_writer_keeps_saved_episodes_and_resumes(tmp_path, mode):
    root = tmp_path / "demo"
    _run_child(root, mode)
    if mode == "mid_commit":  # info.json already counts the uncommitted episode
        with pytest.raises(storage.DatasetStateError, match="DemoWriter.open"):
            storage.DemoDataset(root)
    w = storage.DemoWriter.open(root)
    assert w.num_episodes == 2
    w.add_episode(_arrays(7, 9), None, task="Resumed.")
    w.close()
    ds = storage.DemoDataset(root)
    assert ds.num_episodes == 3 and [len(e) for e in ds] == [20, 21, 7]
    rng = np.random.default_rng(0)
    first = random_frames(20, rng, **{k: v for k, v in FEATS.items()})
    np.testing.assert_array_equal(ds.episode(0).images["base"], first["images"][:, 0])
    assert ds.episode(2).task == "Resumed." and ds.episode(1).annotation == long_horizon_annotation(1, 21)
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    assert len(LeRobotDataset("local/onetwovla", root=root)) == 48


def test_dataset_feeds_the_training_sampler(written):
    from onetwovla.data import keys
    from onetwovla.data.samples import FrameSource, SampleConfig, TrainingSampler
    from onetwovla.data.tokenizer import OneTwoTokenizer

    root, eps = written
    src = FrameSource.from_dataset(root)
    assert len(src) == 41 and src.images.shape == (41, 2, 16, 16, 3) and src.objects.shape == (41, 2, 4)
    tok = OneTwoTokenizer.build([eps[0][1].instruction], vocab_size=300)
    b = TrainingSampler([src], tok, SampleConfig(seed=0)).sample(16)
    for i in range(16):
        ep, t = int(b[keys.EPISODE][i]), int(b[keys.FRAME][i])
        np.testing.assert_array_equal(
            b[keys.IMAGES][i, 0].permute(1, 2, 0).numpy(), eps[ep][0]["images"][t, 0]
        )
        np.testing.assert_allclose(b[keys.STATE][i, -1].numpy(), eps[ep][0]["proprio"][t])


def test_video_mode_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="too small for video"):
        storage.DemoWriter.create(tmp_path / "small", storage.demo_features(**FEATS), use_videos=True)
    feats = dict(image_size=32, max_objects=2, object_dim=4)
    w = storage.DemoWriter.create(tmp_path / "v", storage.demo_features(**feats), use_videos=True)
    arr = random_frames(16, rng, **feats)
    arr["images"][:] = (np.arange(16) * 15).astype(np.uint8)[:, None, None, None, None]  # flat colours
    w.add_episode(arr, long_horizon_annotation(0, 16))
    w.close()
    assert list((tmp_path / "v" / "videos").rglob("*.mp4"))
    e = storage.DemoDataset(tmp_path / "v").episode(0)
    assert np.abs(e.images["base"].astype(int) - arr["images"][:, 0]).max() <= 3  # lossy codec
    np.testing.assert_array_equal(e.proprio, arr["proprio"])


def test_writer_killed_before_its_first_commit(tmp_path):
    root = tmp_path / "demo"
    _run_child(root, "first_episode")
    with pytest.raises(storage.DatasetStateError, match="no committed episode"):
        storage.DemoDataset(root)
    with pytest.raises(storage.DatasetStateError, match="nothing was committed"):
        storage.DemoWriter.open(root)
    w = storage.DemoWriter.open_or_create(root, storage.demo_features(**FEATS))
    w.add_episode(_arrays(5, 0), None, task="Again.")
    w.close()
    assert storage.DemoDataset(root).num_episodes == 1


def test_batched_image_embedding_matches_lerobot(tmp_path):
    """The writer's batched embedding gives LeRobot's table, and LeRobot's own function is back after."""
    import datasets
    from lerobot.datasets import dataset_writer
    from lerobot.datasets.io_utils import embed_images
    from PIL import Image

    rng = np.random.default_rng(0)
    paths = []
    for i in range(7):
        p = tmp_path / f"frame_{i}.png"
        Image.fromarray(rng.integers(0, 255, (8, 8, 3), dtype=np.uint8)).save(p)
        paths.append(str(p))
    feats = datasets.Features({"img": datasets.Image(), "x": datasets.Value("float32")})
    ds = datasets.Dataset.from_dict({"img": paths, "x": list(range(7))}, features=feats)
    ours, theirs = storage._embed_images_batched(ds), embed_images(ds)
    assert ours.data.table.equals(theirs.data.table)
    assert ours.format == theirs.format == ds.format
    assert ours.data.table.column("img")[3].as_py()["bytes"] == Path(paths[3]).read_bytes()
    before = dataset_writer.embed_images
    with storage._batched_image_embedding():
        assert dataset_writer.embed_images is storage._embed_images_batched
    assert dataset_writer.embed_images is before
