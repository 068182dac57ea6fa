"""Demonstrations as LeRobot v3 datasets with the interval annotation inside the dataset folder.

Layout (one folder is the whole dataset; ``LeRobotDataset(repo_id, root=folder)`` opens it)::

    folder/
      data/chunk-000/file-000.parquet ...      LeRobot frames: images, proprio, objects, action, task
      meta/info.json, stats.json, tasks.parquet, episodes/...
      meta/onetwovla/annotations.jsonl         one EpisodeAnnotation per line (paper Sec. 3.2)
      meta/onetwovla/commit.json               the last committed state (episodes, frames, files)
      meta/onetwovla/snapshot-<n>/             copies of info.json / stats.json / tasks.parquet at commit n
      meta/onetwovla/cache/<key>/*.npy         decoded arrays for fast training-time reads

Crash safety: LeRobot writes parquet footers and metadata only on ``finalize()``, and rewrites
``info.json`` / ``stats.json`` in place. ``DemoWriter`` therefore commits after every
``commit_every`` episodes: finalize, write the annotations atomically, snapshot the small metadata
files, then atomically replace ``commit.json`` (the commit point), and resume LeRobot writing,
which always starts new files. Reopening a folder with ``DemoWriter.open`` (or ``recover``) deletes
every file that is not in the last commit and restores the snapshot, so a killed writer loses at
most the uncommitted episodes and never corrupts committed ones.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import io
import json
import logging
import os
import shutil
import tempfile
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from onetwovla.data import keys
from onetwovla.data.annotation import (
    ACTING,
    AnnotationError,
    EpisodeAnnotation,
    Interval,
    _atomic_write_text,
    read_annotations_jsonl,
    write_annotations_jsonl,
)

log = logging.getLogger(__name__)

PROPRIO = "observation.proprio"
OBJECTS = "observation.objects"
ACTION = "action"
TASK = "task"
IMAGE_PREFIX = "observation.images."
OURS = Path("meta") / "onetwovla"
ANNOTATIONS = OURS / "annotations.jsonl"
COMMIT = OURS / "commit.json"
SNAPSHOT_FILES = ("meta/info.json", "meta/stats.json", "meta/tasks.parquet")
LEROBOT_DIRS = ("data", "meta", "videos", "images")
DEFAULT_REPO_ID = "local/onetwovla"
# torchcodec needs system FFmpeg libraries that are often absent; pyav always works (and naming it
# skips LeRobot's noisy torchcodec probe).
VIDEO_BACKEND = "pyav"
MIN_VIDEO_SIZE = 32  # the SVT-AV1 encoder dies with SIGFPE on 16 and 24 px frames


class DatasetStateError(RuntimeError):
    """The dataset folder is not in a committed state (or cannot be recovered)."""


def image_key(camera: str) -> str:
    return IMAGE_PREFIX + camera


def demo_features(
    image_size: int | tuple[int, int] = 64,
    proprio_dim: int = 7,
    action_dim: int = 7,
    max_objects: int | None = 4,
    object_dim: int = 8,
    cameras: Sequence[str] = keys.CAMERAS,
    use_videos: bool = False,
) -> dict[str, dict]:
    """LeRobot feature spec of a demonstration dataset; ``max_objects=None`` leaves out object rows."""
    h, w = (image_size, image_size) if isinstance(image_size, int) else image_size
    feats: dict[str, dict] = {}
    for cam in cameras:
        feats[image_key(cam)] = {
            "dtype": "video" if use_videos else "image",
            "shape": (h, w, 3),
            "names": ["height", "width", "channels"],
        }
    feats[PROPRIO] = {
        "dtype": "float32",
        "shape": (proprio_dim,),
        "names": ["x", "y", "z", "rx", "ry", "rz", "gripper"][:proprio_dim]
        if proprio_dim <= 7
        else [f"p{i}" for i in range(proprio_dim)],
    }
    if max_objects:
        feats[OBJECTS] = {"dtype": "float32", "shape": (max_objects, object_dim), "names": None}
    feats[ACTION] = {
        "dtype": "float32",
        "shape": (action_dim,),
        "names": ["dx", "dy", "dz", "drx", "dry", "drz", "gripper"][:action_dim]
        if action_dim <= 7
        else [f"a{i}" for i in range(action_dim)],
    }
    return feats


def _lerobot():
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    return LeRobotDataset


def _embed_images_batched(dataset):
    """LeRobot's ``io_utils.embed_images`` (the PNG files' bytes into the Arrow table before the
    episode's parquet is written), mapped over batches of rows instead of row by row: the same
    table, without the per-row cost of ``datasets.map`` (0.7 s of a 136-frame, two-camera episode's
    1.9 s save on a 2-core Xeon)."""
    from datasets.table import embed_table_storage

    fmt = dataset.format
    dataset = dataset.with_format("arrow").map(embed_table_storage, batched=True, batch_size=1000)
    return dataset.with_format(**fmt)


@contextlib.contextmanager
def _batched_image_embedding():
    """Save episodes with :func:`_embed_images_batched` in place of LeRobot's row-by-row version."""
    from lerobot.datasets import dataset_writer

    previous = dataset_writer.embed_images
    dataset_writer.embed_images = _embed_images_batched
    try:
        yield
    finally:
        dataset_writer.embed_images = previous


@contextlib.contextmanager
def _quiet_progress_bars():
    """Hide the HF ``datasets`` progress bars LeRobot opens per saved episode."""
    import datasets

    was_disabled = datasets.is_progress_bar_enabled() is False
    datasets.disable_progress_bars()
    try:
        yield
    finally:
        if not was_disabled:
            datasets.enable_progress_bars()


def default_annotation(episode: int, num_frames: int, task: str) -> EpisodeAnnotation:
    """A single acting interval without reasoning (demonstrations that were not annotated)."""
    return EpisodeAnnotation(episode, num_frames, task or "Do the task.", (Interval(ACTING, 0, num_frames),))


# ---------------------------------------------------------------------- commit / recovery
def _files_under(root: Path) -> dict[str, int]:
    out = {}
    for d in LEROBOT_DIRS:
        base = root / d
        if not base.exists():
            continue
        for p in base.rglob("*"):
            rel = p.relative_to(root).as_posix()
            if p.is_file() and not rel.startswith(OURS.as_posix() + "/"):
                out[rel] = p.stat().st_size
    return out


def read_commit(root: str | os.PathLike) -> dict | None:
    path = Path(root) / COMMIT
    if not path.exists():
        return None
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as err:  # the commit file is replaced atomically, so this is tampering
        raise DatasetStateError(f"{path}: unreadable commit record ({err})") from err


def _write_commit(root: Path, episodes: int, frames: int) -> dict:
    n = episodes
    snap = OURS / f"snapshot-{n:06d}"
    tmp = Path(tempfile.mkdtemp(dir=root / OURS, prefix=".snapshot-"))
    for rel in SNAPSHOT_FILES:
        src = root / rel
        if src.exists():
            shutil.copy2(src, tmp / Path(rel).name)
    if (root / snap).exists():
        shutil.rmtree(root / snap)
    os.replace(tmp, root / snap)
    record = {
        "episodes": episodes,
        "frames": frames,
        "files": _files_under(root),
        "snapshot": snap.as_posix(),
    }
    old = read_commit(root)
    _atomic_write_text(root / COMMIT, json.dumps(record, indent=1))
    if old is not None and old.get("snapshot") != record["snapshot"]:
        shutil.rmtree(root / old["snapshot"], ignore_errors=True)
    return record


def recover(root: str | os.PathLike) -> dict | None:
    """Bring ``root`` back to its last commit: delete uncommitted files, restore the metadata
    snapshot, drop uncommitted annotations. Returns the commit record (None: nothing committed,
    and the folder's LeRobot content was removed)."""
    root = Path(root)
    if not (root / OURS).exists():
        raise DatasetStateError(f"{root}: not a dataset written by DemoWriter (no {OURS})")
    commit = read_commit(root)
    if commit is None:
        for d in LEROBOT_DIRS:
            target = root / d
            if d == "meta":
                for p in list(target.iterdir()) if target.exists() else []:
                    if p.name != OURS.name:
                        shutil.rmtree(p) if p.is_dir() else p.unlink()
            elif target.exists():
                shutil.rmtree(target)
        (root / ANNOTATIONS).unlink(missing_ok=True)
        log.warning("%s: no committed episode; uncommitted content removed", root)
        return None
    committed = commit["files"]
    removed = []
    for rel in _files_under(root):
        if rel not in committed:
            (root / rel).unlink()
            removed.append(rel)
    snap = root / commit["snapshot"]
    for rel in SNAPSHOT_FILES:
        src = snap / Path(rel).name
        if src.exists() and (not (root / rel).exists() or (root / rel).read_bytes() != src.read_bytes()):
            shutil.copy2(src, root / rel)
            removed.append(f"{rel} (restored)")
    for rel, size in committed.items():
        p = root / rel
        if not p.exists() or p.stat().st_size != size:
            raise DatasetStateError(f"{root}: committed file {rel} is missing or changed; cannot recover")
    for d in LEROBOT_DIRS:
        base = root / d
        if base.exists():
            for p in sorted(base.rglob("*"), key=lambda q: len(q.parts), reverse=True):
                if p.is_dir() and not any(p.iterdir()):
                    p.rmdir()
    ann_path = root / ANNOTATIONS
    anns = read_annotations_jsonl(ann_path) if ann_path.exists() else []
    kept = [a for a in anns if a.episode < commit["episodes"]]
    if len(kept) != len(anns):
        write_annotations_jsonl(ann_path, kept)
        removed.append(f"{len(anns) - len(kept)} uncommitted annotation(s)")
    for p in (root / OURS).glob("*snapshot-*"):
        if p.as_posix() != (root / commit["snapshot"]).as_posix():
            shutil.rmtree(p, ignore_errors=True)
    if removed:
        log.warning("%s: recovered to commit of %d episodes; removed %s", root, commit["episodes"], removed)
    return commit


# ---------------------------------------------------------------------- writer
class DemoWriter:
    """Append demonstrations (frames + interval annotation) to a LeRobot v3 dataset folder.

    >>> w = DemoWriter.create(folder, demo_features(64))          # doctest: +SKIP
    >>> w.add_episode(arrays, annotation); w.close()               # doctest: +SKIP
    >>> w = DemoWriter.open(folder)  # resumes after the last committed episode  # doctest: +SKIP
    """

    def __init__(
        self,
        root: Path,
        dataset,
        repo_id: str,
        commit_every: int,
        annotations: list[EpisodeAnnotation],
        committed_frames: int,
    ):
        self.root = root
        self._ds = dataset
        self.repo_id = repo_id
        self.commit_every = max(1, int(commit_every))
        self._annotations = annotations
        self._pending = 0
        self._frames = committed_frames
        self._frames_in_episode = 0
        self._task = ""
        self._closed = False

    # construction ---------------------------------------------------------------
    @classmethod
    def create(
        cls,
        root: str | os.PathLike,
        features: Mapping[str, dict] | None = None,
        fps: int = 20,
        use_videos: bool = False,
        repo_id: str = DEFAULT_REPO_ID,
        commit_every: int = 1,
        robot_type: str = "onetwovla_sim",
    ) -> DemoWriter:
        """Start a new dataset in ``root`` (which must not hold one)."""
        root = Path(root)
        if (root / "meta" / "info.json").exists() or (root / OURS).exists():
            raise FileExistsError(f"{root} already holds a dataset; use DemoWriter.open to append")
        feats = dict(features or demo_features(use_videos=use_videos))
        if use_videos:
            feats = {k: ({**v, "dtype": "video"} if v["dtype"] == "image" else v) for k, v in feats.items()}
            for k, v in feats.items():
                if v["dtype"] == "video" and min(v["shape"][:2]) < MIN_VIDEO_SIZE:
                    raise ValueError(
                        f"{k}: frames of {v['shape'][:2]} px are too small for video storage (the AV1 "
                        f"encoder crashes below {MIN_VIDEO_SIZE} px); store them as images (use_videos=False)"
                    )
        if root.exists() and any(root.iterdir()):
            raise FileExistsError(f"{root} exists and is not empty")
        if root.exists():
            root.rmdir()  # LeRobot creates the folder itself
        root.parent.mkdir(parents=True, exist_ok=True)
        LeRobotDataset = _lerobot()
        ds = LeRobotDataset.create(
            repo_id,
            fps=fps,
            features=feats,
            root=root,
            robot_type=robot_type,
            use_videos=use_videos,
            video_backend=VIDEO_BACKEND,
        )
        (root / OURS).mkdir(parents=True, exist_ok=True)
        return cls(root, ds, repo_id, commit_every, [], 0)

    @classmethod
    def open(cls, root: str | os.PathLike, repo_id: str | None = None, commit_every: int = 1) -> DemoWriter:
        """Resume appending to ``root`` after recovering its last commit."""
        root = Path(root)
        commit = recover(root)
        if commit is None:
            raise DatasetStateError(
                f"{root}: nothing was committed (the first writer was killed before its first episode "
                "was saved); the folder was cleared: create the dataset again"
            )
        repo_id = repo_id or DEFAULT_REPO_ID
        LeRobotDataset = _lerobot()
        ds = LeRobotDataset.resume(repo_id, root=root, video_backend=VIDEO_BACKEND)
        anns = read_annotations_jsonl(root / ANNOTATIONS) if (root / ANNOTATIONS).exists() else []
        if len(anns) != commit["episodes"]:
            raise DatasetStateError(
                f"{root}: {commit['episodes']} committed episodes but {len(anns)} annotations "
                f"in {ANNOTATIONS}"
            )
        return cls(root, ds, repo_id, commit_every, anns, int(commit["frames"]))

    @classmethod
    def open_or_create(
        cls, root: str | os.PathLike, features: Mapping[str, dict] | None = None, **kwargs
    ) -> DemoWriter:
        root = Path(root)
        if (root / OURS).exists():
            try:
                return cls.open(root, commit_every=kwargs.get("commit_every", 1))
            except DatasetStateError as err:
                if "nothing was committed" not in str(err):
                    raise
                for d in LEROBOT_DIRS:  # only empty folders are left: start afresh
                    shutil.rmtree(root / d, ignore_errors=True)
        return cls.create(root, features, **kwargs)

    # properties -------------------------------------------------------------------
    @property
    def features(self) -> dict[str, dict]:
        return self._ds.meta.features

    @property
    def num_episodes(self) -> int:
        """Episodes saved so far (committed or pending)."""
        return len(self._annotations)

    @property
    def cameras(self) -> tuple[str, ...]:
        return tuple(k[len(IMAGE_PREFIX) :] for k in self.features if k.startswith(IMAGE_PREFIX))

    # writing ---------------------------------------------------------------------------
    def add_frame(
        self,
        images: Mapping[str, np.ndarray],
        proprio: np.ndarray,
        action: np.ndarray,
        task: str,
        objects: np.ndarray | None = None,
    ) -> None:
        """Buffer one frame of the current episode (``images`` by camera name, (H, W, 3) uint8)."""
        frame: dict[str, Any] = {
            TASK: str(task),
            PROPRIO: np.asarray(proprio, np.float32),
            ACTION: np.asarray(action, np.float32),
        }
        for cam in self.cameras:
            if cam not in images:
                raise KeyError(f"frame {self._frames_in_episode}: missing image for camera {cam!r}")
            frame[image_key(cam)] = np.asarray(images[cam], np.uint8)
        if OBJECTS in self.features:
            if objects is None:
                raise KeyError(
                    f"frame {self._frames_in_episode}: the dataset stores {OBJECTS} but none was given"
                )
            frame[OBJECTS] = np.asarray(objects, np.float32)
        self._ds.add_frame(frame)
        self._task = str(task)
        self._frames_in_episode += 1

    def end_episode(self, annotation: EpisodeAnnotation | None = None) -> int:
        """Save the buffered frames as one episode with its annotation; returns the episode index.

        The annotation's ``episode`` is set to the dataset index; its ``num_frames`` must match."""
        n = self._frames_in_episode
        if n == 0:
            raise ValueError("end_episode: no frames were added")
        index = self.num_episodes
        if annotation is None:
            annotation = default_annotation(index, n, self._task)
        if annotation.num_frames != n:
            self._ds.clear_episode_buffer()
            self._frames_in_episode = 0
            raise AnnotationError(
                annotation.episode,
                None,
                "num_frames",
                f"annotation has {annotation.num_frames} frames, episode has {n}",
            )
        if annotation.episode != index:
            annotation = dataclasses.replace(annotation, episode=index)
        with _quiet_progress_bars(), _batched_image_embedding():
            # in-process video encoding: a forked encoder pool can die in processes that already
            # run torch / memmap threads, and it gains nothing on a few cores
            self._ds.save_episode(parallel_encoding=False)
        self._annotations.append(annotation)
        self._frames += n
        self._frames_in_episode = 0
        self._pending += 1
        if self._pending >= self.commit_every:
            self.commit()
        return index

    def discard_episode(self) -> None:
        """Drop the buffered frames of the current episode."""
        self._ds.clear_episode_buffer()
        self._frames_in_episode = 0

    def add_episode(
        self,
        arrays: Mapping[str, np.ndarray],
        annotation: EpisodeAnnotation | None = None,
        task: str | None = None,
    ) -> int:
        """Save a whole episode from arrays: ``images`` (T, C, H, W, 3) in ``cameras`` order or
        ``images.<camera>`` (T, H, W, 3), ``proprio`` (T, D_s), ``action`` (T, D_a), optional
        ``objects`` (T, K, D_obj)."""
        proprio = np.asarray(arrays["proprio"])
        t = len(proprio)
        task = task or (annotation.instruction if annotation is not None else "")
        if not task:
            raise ValueError("add_episode: a task (instruction) is needed")
        cams = self.cameras
        if "images" in arrays:
            imgs = np.asarray(arrays["images"])
            per_cam = {c: imgs[:, i] for i, c in enumerate(cams)}
        else:
            per_cam = {c: np.asarray(arrays[f"images.{c}"]) for c in cams}
        for name, arr in (("action", arrays["action"]), *((f"images.{c}", a) for c, a in per_cam.items())):
            if len(arr) != t:
                raise ValueError(f"add_episode: {name} has {len(arr)} frames, proprio has {t}")
        objects = arrays.get("objects")
        for i in range(t):
            self.add_frame(
                {c: per_cam[c][i] for c in cams},
                proprio[i],
                arrays["action"][i],
                task,
                None if objects is None else objects[i],
            )
        return self.end_episode(annotation)

    def commit(self) -> None:
        """Make every saved episode durable (see the module docstring)."""
        if self._pending == 0:
            return
        self._ds.finalize()
        write_annotations_jsonl(self.root / ANNOTATIONS, self._annotations)
        _write_commit(self.root, len(self._annotations), self._frames)
        self._pending = 0
        if not self._closed:
            self._ds = _lerobot().resume(self.repo_id, root=self.root, video_backend=VIDEO_BACKEND)

    def close(self) -> None:
        """Commit pending episodes and release LeRobot's writers (buffered frames are dropped)."""
        if self._closed:
            return
        self._closed = True
        if self._frames_in_episode:
            log.warning("closing with %d unsaved frames: discarded", self._frames_in_episode)
            self._ds.clear_episode_buffer()
        if self._pending:
            self.commit()
        self._ds.finalize()

    def __enter__(self) -> DemoWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# ---------------------------------------------------------------------- reader
@dataclass
class EpisodeData:
    """One episode as numpy arrays: ``images[camera]`` (T, H, W, 3) uint8, ``proprio`` (T, D_s),
    ``action`` (T, D_a), ``objects`` (T, K, D_obj) or None."""

    episode: int
    images: dict[str, np.ndarray]
    proprio: np.ndarray
    action: np.ndarray
    objects: np.ndarray | None
    task: str
    annotation: EpisodeAnnotation

    def __len__(self) -> int:
        return len(self.proprio)


def _place_cache(tmp: Path, cdir: Path) -> None:
    """Move the finished cache folder ``tmp`` to ``cdir``. Several processes (a training and an
    evaluation probe of one job) may build the same key at once: where another one has already
    placed a complete cache there, it is kept and ``tmp`` is dropped (same key, same content)."""
    if (cdir / "done").exists():
        shutil.rmtree(tmp)
        return
    shutil.rmtree(cdir, ignore_errors=True)  # an incomplete one left by a killed process
    try:
        os.replace(tmp, cdir)
    except OSError:
        if not (cdir / "done").exists():
            raise
        shutil.rmtree(tmp)  # another process placed it between the check and the move


class DemoDataset:
    """Read a demonstration folder as numpy arrays, decoded once and cached as ``.npy`` files.

    Reading the parquet files directly (and caching the decoded frames) avoids the per-frame
    overhead of ``LeRobotDataset.__getitem__`` (~200-300 frames/s).
    """

    def __init__(
        self, root: str | os.PathLike, cache: bool = True, cache_dir: str | os.PathLike | None = None
    ):
        self.root = Path(root)
        info_path = self.root / "meta" / "info.json"
        if not info_path.exists():
            raise FileNotFoundError(f"{self.root}: no LeRobot dataset (missing meta/info.json)")
        self.info = json.loads(info_path.read_text())
        self.commit = read_commit(self.root) if (self.root / OURS).exists() else None
        if (self.root / OURS).exists():
            if self.commit is None:
                raise DatasetStateError(f"{self.root}: no committed episode yet")
            if self.info["total_episodes"] != self.commit["episodes"]:
                raise DatasetStateError(
                    f"{self.root}: meta/info.json lists {self.info['total_episodes']} episodes but "
                    f"{self.commit['episodes']} are committed (a writer is running or was killed); "
                    "reopen it with DemoWriter.open (or call storage.recover) first"
                )
        self.features = self.info["features"]
        self.fps = int(self.info["fps"])
        self.cameras = tuple(k[len(IMAGE_PREFIX) :] for k in self.features if k.startswith(IMAGE_PREFIX))
        self._cache_enabled = cache
        self._cache_dir = Path(cache_dir) if cache_dir is not None else self.root / OURS / "cache"
        self._arrays: dict[str, np.ndarray] | None = None
        self._arrays_complete = False  # False: decoded without the camera frames
        self._tasks: list[str] | None = None
        ann_path = self.root / ANNOTATIONS
        self._annotations = (
            {a.episode: a for a in read_annotations_jsonl(ann_path)} if ann_path.exists() else {}
        )

    # ---------------------------------------------------------------- arrays
    @property
    def num_episodes(self) -> int:
        return int(self.info["total_episodes"])

    @property
    def num_frames(self) -> int:
        return int(self.info["total_frames"])

    def _key(self) -> str:
        h = hashlib.sha1()
        h.update(json.dumps(self.info, sort_keys=True).encode())
        if self.commit is not None:
            h.update(json.dumps(self.commit["files"], sort_keys=True).encode())
        return h.hexdigest()[:16]

    def arrays(self, images: bool = True) -> dict[str, np.ndarray]:
        """All frames concatenated: ``images.<camera>`` (N, H, W, 3) uint8, ``proprio``, ``action``,
        ``objects`` (if stored), ``episode_index``, ``frame_index``, ``task_index`` (N,) int64.

        ``images=False`` may leave the camera frames out: a first read then decodes only the other
        columns (no cache is written; a cache already on disk is memory-mapped, frames included)."""
        if self._arrays is not None and (self._arrays_complete or not images):
            return self._arrays
        cdir = self._cache_dir / self._key()
        if self._cache_enabled and (cdir / "done").exists():
            self._arrays = {p.stem: np.load(p, mmap_mode="r") for p in cdir.glob("*.npy")}
            self._arrays_complete = True
            return self._arrays
        complete = images or not self.cameras
        arrays = self._decode(images=complete)
        if self._cache_enabled and complete:
            cdir.parent.mkdir(parents=True, exist_ok=True)
            tmp = Path(tempfile.mkdtemp(dir=cdir.parent, prefix=".tmp-"))
            for k, v in arrays.items():
                np.save(tmp / f"{k}.npy", v)
            (tmp / "done").write_text("")
            _place_cache(tmp, cdir)
        self._arrays, self._arrays_complete = arrays, complete
        return self._arrays

    def _decode(self, images: bool = True) -> dict[str, np.ndarray]:
        import pyarrow.parquet as pq
        from PIL import Image

        files = sorted((self.root / "data").rglob("*.parquet"))
        if not files:
            raise FileNotFoundError(f"{self.root}: no data parquet files")
        cols: dict[str, list] = {}
        video_cams = [c for c in self.cameras if self.features[image_key(c)]["dtype"] == "video"]
        skip = () if images else tuple(image_key(c) for c in self.cameras)
        for f in files:
            table = pq.read_table(f, columns=[n for n in pq.read_schema(f).names if n not in skip])
            for name in table.column_names:
                cols.setdefault(name, []).append(table.column(name))
        out: dict[str, np.ndarray] = {}

        def flat(name: str, dtype) -> np.ndarray:
            chunks = [c.to_pylist() for c in cols[name]]
            return np.asarray([x for ch in chunks for x in ch], dtype=dtype)

        for name, key in ((PROPRIO, "proprio"), (ACTION, "action"), (OBJECTS, "objects")):
            if name in cols:
                out[key] = flat(name, np.float32)
        for name in ("episode_index", "frame_index", "task_index", "index"):
            out[name] = flat(name, np.int64)
        order = np.argsort(out["index"], kind="stable")
        for k in list(out):
            out[k] = out[k][order]
        for cam in self.cameras if images else ():
            if cam in video_cams:
                continue
            name = image_key(cam)
            imgs = []
            for chunk in cols[name]:
                for item in chunk.to_pylist():
                    imgs.append(np.asarray(Image.open(io.BytesIO(item["bytes"])).convert("RGB")))
            out[f"images.{cam}"] = np.stack(imgs)[order]
        if video_cams and images:
            out.update(self._decode_videos(video_cams, len(order)))
        return out

    def _decode_videos(self, cams: Sequence[str], n: int) -> dict[str, np.ndarray]:
        ds = _lerobot()(DEFAULT_REPO_ID, root=self.root, video_backend=VIDEO_BACKEND)
        out = {f"images.{c}": np.zeros((n, *self.features[image_key(c)]["shape"]), np.uint8) for c in cams}
        for i in range(n):
            item = ds[i]
            for c in cams:
                img = item[image_key(c)]  # (3, H, W) float in [0, 1]
                out[f"images.{c}"][int(item["index"])] = (
                    (img.permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
                )
        return out

    # ---------------------------------------------------------------- episodes
    @property
    def tasks(self) -> list[str]:
        if self._tasks is None:
            import pyarrow.parquet as pq

            t = pq.read_table(self.root / "meta" / "tasks.parquet").to_pandas()
            by_index = {int(i): str(name) for name, i in zip(t.index, t["task_index"])}
            self._tasks = [by_index[i] for i in sorted(by_index)]
        return self._tasks

    def episode_bounds(self) -> np.ndarray:
        """(E, 2) ``[start, end)`` of each episode in ``arrays()`` order."""
        ep = self.arrays(images=False)["episode_index"]
        starts = np.flatnonzero(np.r_[True, ep[1:] != ep[:-1]])
        ends = np.r_[starts[1:], len(ep)]
        return np.stack([starts, ends], axis=1)

    def annotation(self, episode: int) -> EpisodeAnnotation:
        if episode in self._annotations:
            return self._annotations[episode]
        a = self.arrays(images=False)
        idx = np.flatnonzero(a["episode_index"] == episode)
        if len(idx) == 0:
            raise KeyError(f"{self.root}: no episode {episode}")
        return default_annotation(episode, len(idx), self.tasks[int(a["task_index"][idx[0]])])

    def episode(self, episode: int) -> EpisodeData:
        a = self.arrays()
        bounds = self.episode_bounds()
        if not 0 <= episode < len(bounds):
            raise KeyError(f"{self.root}: no episode {episode} (dataset has {len(bounds)})")
        s, e = bounds[episode]
        ann = self.annotation(episode)
        if ann.num_frames != e - s:
            raise AnnotationError(
                episode, None, "num_frames", f"annotation has {ann.num_frames} frames, data {e - s}"
            )
        return EpisodeData(
            episode=episode,
            images={c: np.asarray(a[f"images.{c}"][s:e]) for c in self.cameras},
            proprio=np.asarray(a["proprio"][s:e]),
            action=np.asarray(a["action"][s:e]),
            objects=np.asarray(a["objects"][s:e]) if "objects" in a else None,
            task=self.tasks[int(a["task_index"][s])],
            annotation=ann,
        )

    def __len__(self) -> int:
        return self.num_episodes

    def __iter__(self) -> Iterator[EpisodeData]:
        for i in range(self.num_episodes):
            yield self.episode(i)

    @property
    def annotations(self) -> list[EpisodeAnnotation]:
        return [self.annotation(i) for i in range(self.num_episodes)]
