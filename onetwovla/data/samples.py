"""Training samples: a TorchRL replay buffer over all frames, batches drawn through the supervision rules.

Every frame of every source (robot demonstrations and vision-language images) lives in one
``LazyMemmapStorage``; text never does: prefix/suffix token ids are cached per text variant in a
token table (``SampleSpec.text_key`` determines the text). A batch of size B is drawn as:

1. the ``MixtureSampler`` picks B frame indices: vision-language frames with probability
   ``vl_ratio`` (co-training, paper Sec. 3.3), robot frames otherwise, uniformly;
2. ``supervision.sample_spec`` decides each sample's case (paper appendix "Robot Data Intervals");
3. current and reference images / object rows, the proprio history (frames t-5, t-1, t: 0.25 s and
   0.05 s earlier at 20 Hz, paper appendix "Policy Training"), the action chunk with
   ``action_is_pad`` and the token ids are gathered into a TensorDict with the keys of
   ``onetwovla.data.keys``.

Vision-language samples carry zero proprio and actions with ``action_is_pad`` all True and
``target.action_mask`` False: they only supervise ``[BOR]`` and the reasoning text.

>>> sampler = TrainingSampler([RobotSource.from_dataset(DemoDataset(folder))], tokenizer)  # doctest: +SKIP
>>> batch = sampler.sample(64)                                                            # doctest: +SKIP
"""

from __future__ import annotations

import json
import logging
import os
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.data import LazyMemmapStorage, ReplayBuffer
from torchrl.data.replay_buffers.samplers import Sampler
from torchrl.data.replay_buffers.writers import RoundRobinWriter

from onetwovla.data import keys
from onetwovla.data.annotation import EpisodeAnnotation
from onetwovla.data.storage import DemoDataset
from onetwovla.data.supervision import Case, SampleSpec, SupervisionConfig, sample_spec
from onetwovla.data.tokenizer import OneTwoTokenizer

log = logging.getLogger(__name__)

STAT_NAMES = ("mean", "std", "min", "max", "q01", "q99")


# ---------------------------------------------------------------------- sources
@dataclass
class FrameSource:
    """Frames of one dataset: ``images`` (N, C, H, W, 3) uint8 in ``keys.CAMERAS`` order or None
    (no camera frames: a dataset collected without cameras, or read for object tokens only),
    ``objects`` (N, K, D_obj) or None, ``proprio`` (N, D_s) / ``action`` (N, D_a) or None
    (vision-language), ``annotations`` one per episode, ``bounds`` (E, 2) ``[start, end)`` rows of
    each episode."""

    name: str
    images: np.ndarray | None
    annotations: list[EpisodeAnnotation]
    bounds: np.ndarray
    objects: np.ndarray | None = None
    proprio: np.ndarray | None = None
    action: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.images is not None and (self.images.ndim != 5 or self.images.shape[-1] != 3):
            raise ValueError(f"source {self.name}: images must be (N, C, H, W, 3), got {self.images.shape}")
        given = self._frame_arrays()
        if not given:
            raise ValueError(f"source {self.name}: no frames (neither images, object rows nor proprio)")
        first, n = given[0][0], len(given[0][1])
        for attr, arr in given[1:]:
            if len(arr) != n:
                raise ValueError(f"source {self.name}: {attr} has {len(arr)} rows, {first} {n}")
        if len(self.annotations) != len(self.bounds):
            raise ValueError(
                f"source {self.name}: {len(self.annotations)} annotations for {len(self.bounds)} episodes"
            )
        for ann, (s, e) in zip(self.annotations, self.bounds):
            if ann.num_frames != e - s:
                raise ValueError(
                    f"source {self.name}: episode {ann.episode} annotation has {ann.num_frames} frames, "
                    f"data {e - s}"
                )
            if not ann.vision_language and (self.proprio is None or self.action is None):
                raise ValueError(f"source {self.name}: robot episode {ann.episode} needs proprio and action")

    def _frame_arrays(self) -> list[tuple[str, np.ndarray]]:
        """``(name, array)`` of the per-frame arrays this source holds."""
        arrays = ((a, getattr(self, a)) for a in ("images", "objects", "proprio", "action"))
        return [(a, arr) for a, arr in arrays if arr is not None]

    def __len__(self) -> int:
        return len(self._frame_arrays()[0][1])

    @property
    def vision_language(self) -> np.ndarray:
        """(E,) bool: vision-language episodes."""
        return np.array([a.vision_language for a in self.annotations], dtype=bool)

    def subset(self, episodes: Sequence[int], name: str | None = None) -> FrameSource:
        """The given episodes (positions in ``annotations``), in that order."""
        if not len(episodes):
            raise ValueError(f"source {self.name}: subset of no episodes")
        rows = np.concatenate([np.arange(*self.bounds[e]) for e in episodes])
        lengths = [int(self.bounds[e][1] - self.bounds[e][0]) for e in episodes]
        bounds = np.stack([np.cumsum([0, *lengths[:-1]]), np.cumsum(lengths)], axis=1).astype(np.int64)

        def sel(a: np.ndarray | None) -> np.ndarray | None:
            return None if a is None else np.asarray(a)[rows]

        return FrameSource(
            name or self.name,
            sel(self.images),
            [self.annotations[e] for e in episodes],
            bounds,
            sel(self.objects),
            sel(self.proprio),
            sel(self.action),
        )

    @classmethod
    def from_dataset(
        cls, dataset: DemoDataset | str | os.PathLike, name: str | None = None, images: bool = True
    ) -> FrameSource:
        """All episodes of a demonstration folder (``onetwovla.data.storage``). ``images=False``
        leaves the camera frames out (object-token models read none; they are not decoded); a
        dataset collected without cameras has none either way."""
        ds = dataset if isinstance(dataset, DemoDataset) else DemoDataset(dataset)
        images = images and bool(ds.cameras)
        a = ds.arrays(images=images)
        frames = None
        if images:
            missing = [c for c in keys.CAMERAS if c not in ds.cameras]
            if missing:
                raise ValueError(f"{ds.root}: cameras {missing} missing (have {ds.cameras})")
            frames = np.stack([np.asarray(a[f"images.{c}"]) for c in keys.CAMERAS], axis=1)
        return cls(
            name=name or str(ds.root),
            images=frames,
            annotations=ds.annotations,
            bounds=ds.episode_bounds(),
            objects=np.asarray(a["objects"]) if "objects" in a else None,
            proprio=np.asarray(a["proprio"]),
            action=np.asarray(a["action"]),
        )

    @classmethod
    def from_episodes(
        cls,
        name: str,
        episodes: Sequence[Mapping[str, np.ndarray]],
        annotations: Sequence[EpisodeAnnotation],
    ) -> FrameSource:
        """From per-episode arrays (``images`` (T, C, H, W, 3), ``objects``, ``proprio``, ``action``);
        vision-language episodes may leave out ``proprio`` and ``action``, robot episodes ``images``."""
        lengths = [len(e["images"] if e.get("images") is not None else e["proprio"]) for e in episodes]
        bounds = np.stack([np.cumsum([0, *lengths[:-1]]), np.cumsum(lengths)], axis=1)

        def cat(key: str) -> np.ndarray | None:
            have = [key in e and e[key] is not None for e in episodes]
            if not any(have):
                return None
            ref = next(e[key] for e in episodes if key in e and e[key] is not None)
            parts = [
                np.asarray(e[key]) if ok else np.zeros((n, *ref.shape[1:]), ref.dtype)
                for e, ok, n in zip(episodes, have, lengths)
            ]
            return np.concatenate(parts)

        return cls(
            name, cat("images"), list(annotations), bounds, cat("objects"), cat("proprio"), cat("action")
        )


RobotSource = FrameSource  # alias used in docs and recipes


# ---------------------------------------------------------------------- normalisation statistics
def compute_stats(values: np.ndarray) -> dict[str, np.ndarray]:
    """Mean/std/min/max and the 1st/99th percentiles over all rows (not averaged per episode)."""
    v = np.asarray(values, dtype=np.float64).reshape(len(values), -1)
    if len(v) == 0:
        raise ValueError("compute_stats: no rows")
    return {
        "mean": v.mean(0).astype(np.float32),
        "std": v.std(0).astype(np.float32),
        "min": v.min(0).astype(np.float32),
        "max": v.max(0).astype(np.float32),
        "q01": np.quantile(v, 0.01, axis=0).astype(np.float32),
        "q99": np.quantile(v, 0.99, axis=0).astype(np.float32),
    }


def source_stats(source: FrameSource) -> dict[str, dict[str, np.ndarray]]:
    """Stats of ``observation.state`` (proprio) and ``action`` over the robot frames of a source."""
    rows = _robot_rows(source)
    if source.proprio is None or source.action is None or len(rows) == 0:
        raise ValueError(f"source {source.name}: no robot frames for statistics")
    return {keys.STATE: compute_stats(source.proprio[rows]), keys.ACTION: compute_stats(source.action[rows])}


def stats_to_json(stats: Mapping[str, Mapping[str, np.ndarray]]) -> str:
    return json.dumps(
        {k: {s: np.asarray(v).tolist() for s, v in d.items()} for k, d in stats.items()}, indent=1
    )


def stats_from_json(text: str) -> dict[str, dict[str, np.ndarray]]:
    return {
        k: {s: np.asarray(v, dtype=np.float32) for s, v in d.items()} for k, d in json.loads(text).items()
    }


def _robot_rows(source: FrameSource) -> np.ndarray:
    vl = source.vision_language
    parts = [np.arange(s, e) for (s, e), is_vl in zip(source.bounds, vl) if not is_vl]
    return np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64)


def _frame_weights(
    ann: EpisodeAnnotation, reasoning_weight: float, failure_weight: float = 1.0
) -> np.ndarray:
    """Per-frame draw weights of one robot episode: ``reasoning_weight`` inside reasoning intervals,
    ``failure_weight`` in the acting intervals after a failure's reasoning (the retry)."""
    w = np.ones(ann.num_frames, np.float64)
    for iv in ann.intervals:
        if iv.is_reasoning:
            w[iv.start : iv.end] = reasoning_weight
    for iv in ann.after_failure():
        w[iv.start : iv.end] = failure_weight
    return w


# ---------------------------------------------------------------------- sampler
class MixtureSampler(Sampler):
    """Draws storage indices: vision-language rows with probability ``vl_ratio``, robot rows
    otherwise (uniformly within each group, or robot rows by ``robot_weights``). Pure numpy/torch:
    no compiled extension needed."""

    def __init__(
        self,
        robot_rows: np.ndarray,
        vl_rows: np.ndarray,
        vl_ratio: float,
        seed: int = 0,
        robot_weights: np.ndarray | None = None,
    ):
        super().__init__()
        if not 0.0 <= vl_ratio <= 1.0:
            raise ValueError(f"vl_ratio={vl_ratio} must be in [0, 1]")
        if vl_ratio > 0 and len(vl_rows) == 0:
            raise ValueError(f"vl_ratio={vl_ratio} but no vision-language frames were given")
        if vl_ratio < 1 and len(robot_rows) == 0:
            raise ValueError("no robot frames were given (set vl_ratio=1 for vision-language only)")
        self.robot_rows = torch.as_tensor(robot_rows, dtype=torch.int64)
        self.vl_rows = torch.as_tensor(vl_rows, dtype=torch.int64)
        self.vl_ratio = float(vl_ratio)
        self.rng = np.random.default_rng(seed)
        self._robot_cdf = None  # None: uniform over the robot rows
        if robot_weights is not None:
            w = np.asarray(robot_weights, dtype=np.float64)
            if w.shape != (len(robot_rows),) or not (w > 0).all():
                raise ValueError(f"robot_weights: {len(robot_rows)} positive weights expected, got {w.shape}")
            if not np.all(w == w[0]):
                self._robot_cdf = np.cumsum(w) / w.sum()

    def _robot_draw(self, n: int) -> np.ndarray:
        if self._robot_cdf is None:
            return self.rng.integers(len(self.robot_rows), size=n)
        i = np.searchsorted(self._robot_cdf, self.rng.random(n), side="right")
        return np.minimum(i, len(self.robot_rows) - 1)

    def sample(self, storage, batch_size: int) -> tuple[torch.Tensor, dict]:
        n_vl = (
            int(self.rng.binomial(batch_size, self.vl_ratio))
            if 0 < self.vl_ratio < 1
            else (batch_size if self.vl_ratio == 1 else 0)
        )
        r = (
            self.robot_rows[torch.as_tensor(self._robot_draw(batch_size - n_vl))]
            if (batch_size - n_vl)
            else torch.zeros(0, dtype=torch.int64)
        )
        v = (
            self.vl_rows[torch.as_tensor(self.rng.integers(len(self.vl_rows), size=n_vl))]
            if n_vl
            else torch.zeros(0, dtype=torch.int64)
        )
        return torch.cat([r, v]), {}

    def _empty(self) -> None:
        pass

    def dumps(self, path) -> None:
        pass

    def loads(self, path) -> None:
        pass

    def state_dict(self) -> dict:
        return {"rng": self.rng.bit_generator.state}

    def load_state_dict(self, state_dict: dict) -> None:
        self.rng.bit_generator.state = state_dict["rng"]


_WAITING_CASES = np.array([Case.ACT_STALE, Case.INTERVENTION_BEFORE], np.int64)
"""Cases acting on the R in force before a reasoning interval: their chunks are the wait's own."""


@dataclass(frozen=True)
class SampleConfig:
    """How batches are built."""

    action_horizon: int = 8
    """Action chunk length H_a; 8 steps = 0.4 s at 20 Hz suits the small CPU models (the authors
    use 16 with pi0)."""
    state_offsets: tuple[int, ...] = (5, 1, 0)
    """Proprio history as frame offsets before t, oldest first: 0.25 s, 0.05 s and now at 20 Hz."""
    max_prefix_len: int = 160
    max_suffix_len: int = 128
    trim_text: bool = True
    """Cut the text tensors of a batch to its longest real sequence (saves compute on CPU)."""
    vl_ratio: float = 0.0
    """Fraction of vision-language samples in a batch (co-training mixture)."""
    max_objects: int | None = None
    """Object rows per sample; None: the largest of the sources (smaller sources are zero-padded)."""
    context_scene: bool = True
    """Keep the scene description of the reasoning in force in the prefix (the paper's layout);
    the trained model's ``OneTwoVLAConfig.context_scene`` follows it, so inference matches."""
    context_plan: bool = True
    """Keep the plan of the reasoning in force in the prefix (the paper's layout); ``False``: its
    history, next step and dialogue only. ``OneTwoVLAConfig.context_plan`` follows it."""
    reasoning_frame_weight: float = 1.0
    """Robot frames inside reasoning intervals are drawn this many times as often as the others
    (1: every robot frame alike, as the authors sample). A reasoning interval spans the few frames
    the robot holds still at a reasoning point, so decisions to reason at rare points (a failure,
    about 1.6% of ``hotpot_regrasp``'s frames) get few samples; a weight above 1 gives them more."""
    failure_frame_weight: float = 1.0
    """Robot frames of the acting intervals after a failure's reasoning (the retract, re-approach
    and regrasp, up to the next reasoning interval) are drawn this many times as often. Needs
    annotations that record each reasoning interval's ``event`` (the simulator's collection and
    ``onetwovla-annotate`` write it)."""
    act_after_reasoning: bool = False
    """The action chunk of a frame inside a reasoning interval (not the episode's last) starts at
    the interval's end when the sample acts on the reasoning of that interval (or on none, the
    baselines): the actions the robot takes once it has reasoned, not the still frames it waits
    through while it does (the paper's robot stands still while it reasons, and so do the
    scripted experts, ``PAUSE`` frames). Samples that act on the stale R (``ACT_STALE``,
    ``INTERVENTION_BEFORE``) keep their own chunk: not yet reasoned, the robot waits. The
    observations of a wait's frames are alike, so chunks that start at different points of it
    teach an average of the first move, spread over the chunk; where the first move is short and
    lateral (TomatoEgg's oil bottle, below the start pose) it comes out a fraction of what is
    needed. ``False``: each frame's own next actions, as the authors sample."""
    seed: int = 0
    supervision: SupervisionConfig = field(default_factory=SupervisionConfig)

    def __post_init__(self) -> None:
        for name in ("reasoning_frame_weight", "failure_frame_weight"):
            if not getattr(self, name) > 0:
                raise ValueError(f"SampleConfig.{name}={getattr(self, name)} must be > 0")
        if self.action_horizon < 1:
            raise ValueError(f"SampleConfig.action_horizon={self.action_horizon} must be >= 1")
        if (
            not self.state_offsets
            or self.state_offsets[-1] != 0
            or list(self.state_offsets) != sorted(self.state_offsets, reverse=True)
            or min(self.state_offsets) < 0
        ):
            raise ValueError(
                f"SampleConfig.state_offsets={self.state_offsets} must be non-negative, decreasing, "
                "ending with 0"
            )
        object.__setattr__(self, "state_offsets", tuple(int(x) for x in self.state_offsets))


class TrainingSampler:
    """Batches of training samples (TensorDicts with ``onetwovla.data.keys``) from frame sources."""

    def __init__(
        self,
        sources: Sequence[FrameSource],
        tokenizer: OneTwoTokenizer,
        cfg: SampleConfig | None = None,
        scratch_dir: str | os.PathLike | None = None,
    ):
        if not sources:
            raise ValueError("TrainingSampler needs at least one source")
        self.cfg = cfg = cfg or SampleConfig()
        self.tokenizer = tokenizer
        self.sources = list(sources)
        # batches carry camera frames when every source has them (object-token models read none)
        self.has_images = all(s.images is not None for s in self.sources)
        shapes = {s.images.shape[1:] for s in self.sources} if self.has_images else set()
        if len(shapes) > 1:
            per = {s.name: tuple(s.images.shape[1:]) for s in self.sources}
            raise ValueError(f"sources disagree on image shape (C, H, W, 3): {per}")
        robot = [s for s in self.sources if s.proprio is not None]
        for attr in ("proprio", "action"):
            dims = {getattr(s, attr).shape[1:] for s in robot}
            if len(dims) > 1:
                raise ValueError(f"robot sources disagree on {attr} shape: {sorted(dims)}")
        obj_srcs = [s for s in self.sources if s.objects is not None]
        obj_dims = {s.objects.shape[2] for s in obj_srcs}
        if len(obj_dims) > 1:
            per = {s.name: int(s.objects.shape[2]) for s in obj_srcs}
            raise ValueError(f"sources disagree on the object-row width: {per}")
        self.object_dim = obj_dims.pop() if obj_dims else 0
        self.max_objects = cfg.max_objects or max((s.objects.shape[1] for s in obj_srcs), default=0)
        self.proprio_dim = robot[0].proprio.shape[1] if robot else 0
        self.action_dim = robot[0].action.shape[1] if robot else 0

        # per-frame tables across sources ------------------------------------------------
        n_total = sum(len(s) for s in self.sources)
        ep_start = np.zeros(n_total, np.int64)
        ep_end = np.zeros(n_total, np.int64)
        ep_key = np.zeros(n_total, np.int64)  # index into self._episodes
        frame = np.zeros(n_total, np.int64)
        act_from = np.arange(n_total, dtype=np.int64)  # the row each frame's action chunk starts at
        self._episodes: list[tuple[int, EpisodeAnnotation]] = []  # (source index, annotation)
        robot_rows, vl_rows, robot_w = [], [], []
        offset = 0
        for si, src in enumerate(self.sources):
            for ann, (s, e) in zip(src.annotations, src.bounds):
                g0, g1 = offset + s, offset + e
                ep_start[g0:g1], ep_end[g0:g1] = g0, g1
                ep_key[g0:g1] = len(self._episodes)
                frame[g0:g1] = np.arange(e - s)
                self._episodes.append((si, ann))
                (vl_rows if ann.vision_language else robot_rows).append(np.arange(g0, g1))
                if not ann.vision_language:
                    robot_w.append(_frame_weights(ann, cfg.reasoning_frame_weight, cfg.failure_frame_weight))
                    if cfg.act_after_reasoning:
                        for iv in ann.intervals:
                            if iv.is_reasoning and iv.end < e - s:
                                act_from[g0 + iv.start : g0 + iv.end] = g0 + iv.end
            if cfg.failure_frame_weight != 1 and src.proprio is not None:
                robot_anns = [a for a in src.annotations if not a.vision_language]
                if robot_anns and not any(a.has_events for a in robot_anns):
                    raise ValueError(
                        f"source {src.name!r}: failure_frame_weight={cfg.failure_frame_weight} needs "
                        "annotations that record each reasoning interval's event, and none of its "
                        f"{len(robot_anns)} episodes does (collected or annotated before events were "
                        "recorded: collect or annotate it again)"
                    )
            offset += len(src)
        self._ep_start, self._ep_end, self._ep_key, self._frame = ep_start, ep_end, ep_key, frame
        self._act_from = act_from
        robot_idx = np.concatenate(robot_rows) if robot_rows else np.zeros(0, np.int64)
        weighted = cfg.reasoning_frame_weight != 1 or cfg.failure_frame_weight != 1
        robot_weights = np.concatenate(robot_w) if robot_w and weighted else None
        vl_idx = np.concatenate(vl_rows) if vl_rows else np.zeros(0, np.int64)

        # replay buffer over all frames ------------------------------------------------------
        self._scratch = (
            tempfile.TemporaryDirectory(prefix="onetwovla-frames-") if scratch_dir is None else None
        )
        sdir = Path(scratch_dir) if scratch_dir is not None else Path(self._scratch.name)
        self.buffer = ReplayBuffer(
            # compilable=True keeps the counters as plain ints instead of multiprocessing Values
            storage=LazyMemmapStorage(n_total, scratch_dir=str(sdir), compilable=True),
            writer=RoundRobinWriter(compilable=True),
            sampler=MixtureSampler(
                robot_idx,
                vl_idx,
                cfg.vl_ratio,
                seed=cfg.seed,
                robot_weights=robot_weights,
            ),
            batch_size=None,
        )
        for src in self.sources:
            self.buffer.extend(self._frames_td(src))
        self._store = self.buffer.storage._storage  # memmapped TensorDict: gather per key with index_select
        self.rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, 1]))

        # token table (grows on demand; one row per text variant) ------------------------------
        self._text_rows: dict[tuple, int] = {}
        self._prefix = torch.zeros((0, cfg.max_prefix_len), dtype=torch.int64)
        self._prefix_mask = torch.zeros((0, cfg.max_prefix_len), dtype=torch.bool)
        self._suffix = torch.zeros((0, cfg.max_suffix_len), dtype=torch.int64)
        self._suffix_mask = torch.zeros((0, cfg.max_suffix_len), dtype=torch.bool)
        self._reason_mask = torch.zeros((0, cfg.max_suffix_len), dtype=torch.bool)
        self._n_text = 0
        self._pending_text: list[tuple[np.ndarray, ...]] = []
        self._robot_count, self._vl_count = len(robot_idx), len(vl_idx)

    # ------------------------------------------------------------------ storage content
    def _frames_td(self, src: FrameSource) -> TensorDict:
        n = len(src)
        objects = torch.zeros((n, self.max_objects, self.object_dim), dtype=torch.float32)
        if src.objects is not None and self.max_objects:
            k = min(self.max_objects, src.objects.shape[1])
            objects[:, :k] = torch.from_numpy(np.array(src.objects[:, :k], dtype=np.float32))
        proprio = torch.zeros((n, self.proprio_dim), dtype=torch.float32)
        action = torch.zeros((n, self.action_dim), dtype=torch.float32)
        if src.proprio is not None:
            proprio[:] = torch.from_numpy(np.array(src.proprio, dtype=np.float32))
            action[:] = torch.from_numpy(np.array(src.action, dtype=np.float32))
        frames = {"objects": objects, "proprio": proprio, "action": action}
        if self.has_images:
            frames["images"] = torch.from_numpy(
                np.ascontiguousarray(np.asarray(src.images).transpose(0, 1, 4, 2, 3))
            )
        return TensorDict(frames, batch_size=[n])

    def __len__(self) -> int:
        return len(self.buffer)

    @property
    def num_robot_frames(self) -> int:
        return self._robot_count

    @property
    def num_vl_frames(self) -> int:
        return self._vl_count

    def stats(self) -> dict[str, dict[str, np.ndarray]]:
        """Normalisation statistics over the robot frames of all sources (recomputed, not averaged):
        proprio, actions and, with object rows, the feature columns of the visible rows (and per
        category: ``category_ids`` with their ``category_mean`` / ``category_std`` rows)."""
        robot = [s for s in self.sources if s.proprio is not None and len(_robot_rows(s))]
        if not robot:
            raise ValueError("no robot frames: no statistics")
        proprio = np.concatenate([s.proprio[_robot_rows(s)] for s in robot])
        action = np.concatenate([s.action[_robot_rows(s)] for s in robot])
        out = {keys.STATE: compute_stats(proprio), keys.ACTION: compute_stats(action)}
        rows = [
            s.objects[_robot_rows(s)].reshape(-1, s.objects.shape[-1]) for s in robot if s.objects is not None
        ]
        if rows:
            rows = np.concatenate(rows)
            rows = rows[rows[:, keys.OBJ_VISIBLE] > 0.5]  # visible rows only
            if len(rows):
                feats = rows[:, keys.OBJ_FEATURES :]
                out[keys.OBJECTS] = compute_stats(feats)
                cats = np.rint(rows[:, keys.OBJ_CATEGORY]).astype(np.int64)
                ids = np.unique(cats[cats > 0])
                mean = np.zeros((len(ids), feats.shape[1]), np.float32)
                std = np.zeros_like(mean)
                for i, c in enumerate(ids):
                    g = feats[cats == c].astype(np.float64)
                    mean[i], std[i] = g.mean(0), g.std(0)
                out[keys.OBJECTS].update(category_ids=ids, category_mean=mean, category_std=std)
        return out

    def stats_tensors(self) -> dict[str, dict[str, torch.Tensor]]:
        return {k: {s: torch.from_numpy(v) for s, v in d.items()} for k, d in self.stats().items()}

    # ------------------------------------------------------------------ text
    def _text_row(self, spec: SampleSpec, source: int) -> int:
        key = (source, *spec.text_key)
        row = self._text_rows.get(key)
        if row is not None:
            return row
        tok, cfg = self.tokenizer, self.cfg
        p, pm = tok.encode_prefix(spec.prefix_text(cfg.context_scene, cfg.context_plan), cfg.max_prefix_len)
        decision_id = tok.bor_id if spec.decision_token == keys.BOR else tok.boa_id
        s, sm, rm = tok.encode_suffix(decision_id, spec.target_text(), cfg.max_suffix_len)
        row = self._n_text
        self._text_rows[key] = row
        self._pending_text.append((p, pm, s, sm, rm))
        self._n_text += 1
        return row

    def _flush_text(self) -> None:
        if not self._pending_text:
            return
        cols = list(zip(*self._pending_text))
        self._prefix = torch.cat([self._prefix, torch.from_numpy(np.stack(cols[0]))])
        self._prefix_mask = torch.cat([self._prefix_mask, torch.from_numpy(np.stack(cols[1]))])
        self._suffix = torch.cat([self._suffix, torch.from_numpy(np.stack(cols[2]))])
        self._suffix_mask = torch.cat([self._suffix_mask, torch.from_numpy(np.stack(cols[3]))])
        self._reason_mask = torch.cat([self._reason_mask, torch.from_numpy(np.stack(cols[4]))])
        self._pending_text.clear()

    # ------------------------------------------------------------------ batches
    def sample(self, batch_size: int) -> TensorDict:
        """One batch (see the module docstring); deterministic given ``SampleConfig.seed``."""
        idx, _ = self.buffer.sampler.sample(self.buffer.storage, batch_size)
        return self.build(idx.numpy())

    def build(self, rows: np.ndarray) -> TensorDict:
        """The batch for the given storage rows (frames), drawing the supervision cases."""
        cfg = self.cfg
        rows = np.asarray(rows, dtype=np.int64)
        b = len(rows)
        h = cfg.action_horizon
        text_row = np.zeros(b, np.int64)
        case = np.zeros(b, np.int64)
        decision = np.zeros(b, np.int64)
        act_mask = np.zeros(b, bool)
        frozen = np.zeros(b, bool)
        dropped = np.zeros(b, bool)
        has_state = np.zeros(b, bool)
        ref_rows = np.zeros(b, np.int64)
        floor_rows = np.zeros(b, np.int64)
        episode = np.zeros(b, np.int64)
        source = np.zeros(b, np.int64)
        for i, r in enumerate(rows):
            si, ann = self._episodes[self._ep_key[r]]
            spec = sample_spec(ann, int(self._frame[r]), self.rng, cfg.supervision)
            start = self._ep_start[r]
            text_row[i] = self._text_row(spec, si)
            case[i] = spec.case
            decision[i] = spec.decision
            act_mask[i] = spec.supervise_actions
            frozen[i] = spec.action_frozen
            dropped[i] = spec.drop_state_history
            has_state[i] = spec.has_state
            ref_rows[i] = start + spec.reference_frame
            floor_rows[i] = start + spec.state_floor
            episode[i] = -1 if ann.vision_language else ann.episode
            source[i] = si
        self._flush_text()
        ends = self._ep_end[rows]

        # state history: rows t - offset, clamped to [floor, t]
        offsets = np.asarray(cfg.state_offsets, np.int64)
        hist = np.maximum(rows[:, None] - offsets[None, :], floor_rows[:, None])  # (B, T_s)
        # action chunk: rows t .. t+H-1 (from the interval's end with act_after_reasoning), padded
        # with the last action past the episode end
        first = np.where(np.isin(case, _WAITING_CASES), rows, self._act_from[rows])
        steps = first[:, None] + np.arange(h)[None, :]  # (B, H_a)
        is_pad = steps >= ends[:, None]
        steps = np.minimum(steps, ends[:, None] - 1)
        steps[frozen] = rows[frozen, None]
        is_pad[~has_state] = True

        st = self._store
        t_img = torch.from_numpy(np.concatenate([rows, ref_rows]))
        objects = torch.index_select(st["objects"], 0, t_img)
        state = torch.index_select(st["proprio"], 0, torch.from_numpy(hist.reshape(-1))).view(
            b, len(offsets), -1
        )
        action = torch.index_select(st["action"], 0, torch.from_numpy(steps.reshape(-1))).view(b, h, -1)
        no_state = torch.from_numpy(~has_state)
        if no_state.any():
            state[no_state] = 0.0
            action[no_state] = 0.0

        tr = torch.from_numpy(text_row)
        prefix, prefix_mask = self._prefix[tr], self._prefix_mask[tr]
        suffix, suffix_mask, reason_mask = self._suffix[tr], self._suffix_mask[tr], self._reason_mask[tr]
        if cfg.trim_text:
            lp = max(int(prefix_mask.sum(1).max()), 1)
            ls = max(int(suffix_mask.sum(1).max()), 1)
            prefix, prefix_mask = prefix[:, :lp], prefix_mask[:, :lp]
            suffix, suffix_mask, reason_mask = suffix[:, :ls], suffix_mask[:, :ls], reason_mask[:, :ls]

        out = TensorDict(
            {
                keys.OBJECTS: objects[:b],
                keys.REF_OBJECTS: objects[b:],
                keys.STATE: state,
                keys.STATE_IS_PAD: no_state,
                keys.PREFIX_TOKENS: prefix,
                keys.PREFIX_MASK: prefix_mask,
                keys.SUFFIX_TOKENS: suffix,
                keys.SUFFIX_MASK: suffix_mask,
                keys.DECISION: torch.from_numpy(decision),
                keys.REASONING_MASK: reason_mask,
                keys.ACTION: action,
                keys.ACTION_IS_PAD: torch.from_numpy(is_pad),
                keys.ACTION_MASK: torch.from_numpy(act_mask),
                keys.CASE: torch.from_numpy(case),
                keys.ACTION_FROZEN: torch.from_numpy(frozen),
                keys.STATE_HISTORY_DROPPED: torch.from_numpy(dropped),
                keys.EPISODE: torch.from_numpy(episode),
                keys.FRAME: torch.from_numpy(self._frame[rows].copy()),
                keys.SOURCE: torch.from_numpy(source),
            },
            batch_size=[b],
        )
        if self.has_images:
            images = torch.index_select(st["images"], 0, t_img)
            out[keys.IMAGES], out[keys.REF_IMAGES] = images[:b], images[b:]
        return out
