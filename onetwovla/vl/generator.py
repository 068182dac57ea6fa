"""Synthetic embodied-reasoning vision-language data (paper Sec. 3.3, appendix "Synthetic
Vision-Language Data Examples").

The paper synthesizes 16,000 images: 6,000 for visual grounding, each with 17
instruction-reasoning pairs (2 by name, 5 spatial, 5 attribute, 5 semantic), and 10,000 with a
long-horizon task and its step-by-step plan, part of them with human-robot interaction; images
are randomly augmented with fisheye distortion or a composited gripper of matched brightness.
:func:`generate_sample` makes one such sample from a seed and an index (rendering a random layout
with :class:`onetwovla.vl.scene.VLScene`, writing its pairs with :mod:`onetwovla.vl.text`,
augmenting with :mod:`onetwovla.vl.augment`); :func:`write_vl_dataset` writes many.

Storage (a shard set; one folder is the whole data set)::

    root/meta.json                    config, counts, cameras, object-row layout, format version
    root/shard-00000.safetensors      images uint8 (n, C, H, W, 3) in keys.CAMERAS order,
                                      objects float32 (n, K, D_obj), index int64 (n,)
    root/shard-00000.jsonl            one EpisodeAnnotation per sample (vision_language=True, one
                                      frame, one reasoning interval whose grounding alternatives are
                                      the pairs), with a "sample" record (kind, pair types, objects,
                                      augmentations)

Sample ``i`` depends only on ``(seed, i)``, so shards are independent: each is written to a
temporary name and renamed when complete, and a rerun skips the complete ones (resumable).
:class:`VLDataset` reads the folder back as an ``onetwovla.data.samples.FrameSource`` for the
training sampler's vision-language mixture (``SampleConfig.vl_ratio``).

>>> cfg = VLConfig(num_samples=4, image_size=32, seed=0)
>>> s = generate_sample(cfg, 0, VLScene(image_size=32))
>>> s.kind in ("grounding", "long_horizon"), s.images.shape
(True, (2, 32, 32, 3))
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from onetwovla.data import keys
from onetwovla.data.annotation import REASONING, EpisodeAnnotation, Interval
from onetwovla.envs.base import DEFAULT_NUM_OBJECTS, OBJECT_COLUMNS
from onetwovla.vl.augment import AugmentConfig, augment
from onetwovla.vl.scene import VL_SPLITS, Layout, VLScene
from onetwovla.vl.text import GROUNDING_COUNTS, NoPairs, TextPairs, grounding_pairs, long_horizon_pairs

log = logging.getLogger(__name__)

FORMAT = "onetwovla-vl-shards"
FORMAT_VERSION = 1
PAPER_NUM_SAMPLES = 16_000
PAPER_GROUNDING = 6_000


@dataclass(frozen=True)
class VLConfig:
    """What :func:`write_vl_dataset` generates; defaults follow the paper's proportions."""

    num_samples: int = PAPER_NUM_SAMPLES
    """Images in total (the paper: 16,000)."""
    grounding_fraction: float = PAPER_GROUNDING / PAPER_NUM_SAMPLES
    """Share of grounding images (6,000 / 16,000); the rest are long-horizon."""
    grounding_counts: dict[str, int] = field(default_factory=lambda: dict(GROUNDING_COUNTS))
    """Pairs per grounding image by reference type (2 / 5 / 5 / 5)."""
    interaction_fraction: float = 0.25
    """Share of long-horizon images with an interaction turn (the paper: 'part of the dataset')."""
    image_size: int = 64
    num_objects: int = DEFAULT_NUM_OBJECTS
    """Object rows per sample; must equal the robot data's (the tasks' default 12)."""
    splits: tuple[str, ...] = VL_SPLITS
    """Catalogue splits the objects come from (never ``unseen``)."""
    objects_per_scene: tuple[int, int] = (3, 6)
    camera_jitter: float = 0.02
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    seed: int = 0
    shard_size: int = 1000

    def __post_init__(self) -> None:
        if self.num_samples < 1:
            raise ValueError(f"VLConfig.num_samples={self.num_samples} must be >= 1")
        for name in ("grounding_fraction", "interaction_fraction"):
            p = getattr(self, name)
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"VLConfig.{name}={p} must lie in [0, 1]")
        if self.shard_size < 1:
            raise ValueError(f"VLConfig.shard_size={self.shard_size} must be >= 1")
        object.__setattr__(self, "splits", tuple(self.splits))
        object.__setattr__(self, "objects_per_scene", tuple(self.objects_per_scene))
        if isinstance(self.augment, dict):
            object.__setattr__(self, "augment", AugmentConfig(**self.augment))

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> VLConfig:
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ValueError(f"unknown VLConfig fields {unknown}; known: {sorted(names)}")
        d = dict(d)
        if isinstance(d.get("augment"), dict):
            a = dict(d["augment"])
            for k in ("fisheye_strength", "gripper_width", "cameras"):
                if k in a:
                    a[k] = tuple(a[k])
            d["augment"] = AugmentConfig(**a)
        return cls(**d)

    @property
    def num_grounding(self) -> int:
        return int(round(self.num_samples * self.grounding_fraction))

    def kinds(self) -> np.ndarray:
        """(N,) bool: True where sample i is a grounding image (exactly ``num_grounding`` of them,
        spread by a permutation drawn from the seed)."""
        is_g = np.zeros(self.num_samples, bool)
        is_g[: self.num_grounding] = True
        return is_g[
            np.random.default_rng(np.random.SeedSequence([self.seed, 7])).permutation(self.num_samples)
        ]


@dataclass
class VLSample:
    """One synthetic image with its pairs: ``images`` (C, H, W, 3) uint8 in ``keys.CAMERAS`` order,
    ``objects`` (K, D_obj) float32."""

    index: int
    kind: str
    layout: Layout
    images: np.ndarray
    objects: np.ndarray
    text: TextPairs
    augmentations: dict

    def annotation(self) -> EpisodeAnnotation:
        """The data layer's vision-language episode: one frame, one reasoning interval whose
        grounding alternatives are the (instruction, R, R_hat) pairs."""
        pairs = self.text.pairs
        ref = (0, 1) if any(g.reasoning is not None for g in pairs) else None  # R in force was seen here
        iv = Interval(REASONING, 0, 1, reference=ref, grounding=pairs)
        return EpisodeAnnotation(self.index, 1, pairs[0].instruction, (iv,), vision_language=True)

    def record(self) -> dict:
        return {
            "index": self.index,
            "kind": self.kind,
            "types": list(self.text.types),
            "interaction": self.text.interaction,
            "template": self.text.template,
            "objects": list(self.layout.names),
            "augmentations": self.augmentations,
        }


def _is_grounding(cfg: VLConfig, index: int, kinds: np.ndarray | None) -> bool:
    return bool((kinds if kinds is not None else cfg.kinds())[index])


def generate_sample(
    cfg: VLConfig, index: int, scene: VLScene, kinds: np.ndarray | None = None, max_tries: int = 50
) -> VLSample:
    """Sample ``index`` of the data set ``cfg`` (deterministic in ``(cfg.seed, index)``)."""
    if not 0 <= index < cfg.num_samples:
        raise IndexError(f"sample {index} out of range [0, {cfg.num_samples})")
    rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, index]))
    grounding = _is_grounding(cfg, index, kinds)
    for _ in range(max_tries):
        layout = scene.sample_layout(rng)
        positions = layout.position_map()
        try:
            if grounding:
                text = grounding_pairs(positions, rng, cfg.grounding_counts)
            else:
                text = long_horizon_pairs(
                    positions, rng, interaction=bool(rng.random() < cfg.interaction_fraction)
                )
        except NoPairs:
            continue
        break
    else:
        raise RuntimeError(f"sample {index}: no layout with enough unique references in {max_tries} tries")
    obs = scene.render(layout)
    images, applied = [], {}
    for cam in keys.CAMERAS:
        img = obs[f"{cam}_image"]
        if cam in cfg.augment.cameras:
            img, info = augment(img, rng, cfg.augment)
            if info:
                applied[cam] = info
        images.append(img)
    return VLSample(
        index,
        "grounding" if grounding else "long_horizon",
        layout,
        np.stack(images),
        obs["objects"].astype(np.float32),
        text,
        applied,
    )


def iter_samples(
    cfg: VLConfig, indices: Iterable[int] | None = None, scene: VLScene | None = None
) -> Iterator[VLSample]:
    """Samples ``indices`` (default: all) of ``cfg`` in order."""
    scene = scene or make_scene(cfg)
    kinds = cfg.kinds()
    for i in indices if indices is not None else range(cfg.num_samples):
        yield generate_sample(cfg, int(i), scene, kinds)


def make_scene(cfg: VLConfig) -> VLScene:
    return VLScene(
        image_size=cfg.image_size,
        num_objects=cfg.num_objects,
        splits=cfg.splits,
        objects_per_scene=cfg.objects_per_scene,
        camera_jitter=cfg.camera_jitter,
    )


# ---------------------------------------------------------------------- writing
def _shard_name(i: int) -> str:
    return f"shard-{i:05d}"


def _atomic_bytes(path: Path, write: Callable[[Path], None]) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        write(Path(tmp))
        os.chmod(tmp, 0o644)  # mkstemp creates owner-only files
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_shard(root: Path, shard: int, samples: list[VLSample]) -> None:
    """Write one shard: arrays first, then its jsonl (the completion mark, renamed last)."""
    from safetensors.numpy import save_file

    base = root / _shard_name(shard)
    arrays = {
        "images": np.ascontiguousarray(np.stack([s.images for s in samples])),
        "objects": np.ascontiguousarray(np.stack([s.objects for s in samples])),
        "index": np.asarray([s.index for s in samples], np.int64),
    }
    _atomic_bytes(base.with_suffix(".safetensors"), lambda p: save_file(arrays, str(p)))
    lines = "".join(
        json.dumps({"annotation": s.annotation().to_dict(), "sample": s.record()}, ensure_ascii=False) + "\n"
        for s in samples
    )
    _atomic_bytes(base.with_suffix(".jsonl"), lambda p: p.write_text(lines, encoding="utf-8"))


def _meta(cfg: VLConfig) -> dict:
    return {
        "format": FORMAT,
        "version": FORMAT_VERSION,
        "config": cfg.to_dict(),
        "cameras": list(keys.CAMERAS),
        "object_columns": list(OBJECT_COLUMNS),
        "num_shards": -(-cfg.num_samples // cfg.shard_size),
    }


def write_vl_dataset(
    root: str | os.PathLike,
    cfg: VLConfig,
    progress: Callable[[int], None] | None = None,
) -> dict:
    """Generate ``cfg`` into ``root`` (resumes: complete shards are kept). ``progress(n)`` is called
    after every sample (the CLI passes a tqdm update). Returns a summary with the wall time and the
    number of pairs per reference type."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    meta_path = root / "meta.json"
    meta = _meta(cfg)
    if meta_path.exists():
        old = json.loads(meta_path.read_text())
        if old.get("config") != json.loads(json.dumps(meta["config"])):
            raise ValueError(f"{root}: holds a data set generated with another config; use an empty folder")
    else:
        _atomic_bytes(meta_path, lambda p: p.write_text(json.dumps(meta, indent=1)))
    scene = make_scene(cfg)
    kinds = cfg.kinds()
    t0 = time.perf_counter()
    written = skipped = 0
    try:
        for shard in range(meta["num_shards"]):
            lo, hi = shard * cfg.shard_size, min(cfg.num_samples, (shard + 1) * cfg.shard_size)
            if (root / _shard_name(shard)).with_suffix(".jsonl").exists():
                skipped += hi - lo
                if progress is not None:
                    progress(hi - lo)
                continue
            samples = []
            for i in range(lo, hi):
                samples.append(generate_sample(cfg, i, scene, kinds))
                if progress is not None:
                    progress(1)
            write_shard(root, shard, samples)
            written += len(samples)
    finally:
        scene.close()
    wall = time.perf_counter() - t0
    ds = VLDataset(root)
    summary = {
        "root": str(root),
        "samples": len(ds),
        "written": written,
        "skipped": skipped,
        "wall_s": wall,
        **ds.summary(),
    }
    log.info("vision-language data: %s", summary)
    return summary


# ---------------------------------------------------------------------- reading
class VLDataset:
    """A synthetic vision-language folder (see the module docstring)."""

    def __init__(self, root: str | os.PathLike):
        self.root = Path(root)
        meta_path = self.root / "meta.json"
        if not meta_path.exists():
            raise FileNotFoundError(f"{self.root}: not a vision-language data set (missing meta.json)")
        self.meta = json.loads(meta_path.read_text())
        if self.meta.get("format") != FORMAT:
            raise ValueError(f"{meta_path}: format {self.meta.get('format')!r}, expected {FORMAT!r}")
        self.config = VLConfig.from_dict(self.meta["config"])
        self.shards = sorted(p.with_suffix("") for p in self.root.glob("shard-*.jsonl"))
        if not self.shards:
            raise FileNotFoundError(f"{self.root}: no complete shard")
        self._records: list[dict] | None = None
        self._annotations: list[EpisodeAnnotation] | None = None

    def _read_jsonl(self) -> None:
        recs, anns = [], []
        for base in self.shards:
            path = base.with_suffix(".jsonl")
            with open(path, encoding="utf-8") as f:
                for lineno, line in enumerate(f, start=1):
                    try:
                        d = json.loads(line)
                        anns.append(EpisodeAnnotation.from_dict(d["annotation"]))
                    except (json.JSONDecodeError, KeyError, ValueError) as err:
                        raise ValueError(f"{path}:{lineno}: bad vision-language record ({err})") from err
                    recs.append(d["sample"])
        self._records, self._annotations = recs, anns

    @property
    def records(self) -> list[dict]:
        if self._records is None:
            self._read_jsonl()
        return self._records  # type: ignore[return-value]

    @property
    def annotations(self) -> list[EpisodeAnnotation]:
        if self._annotations is None:
            self._read_jsonl()
        return self._annotations  # type: ignore[return-value]

    def __len__(self) -> int:
        return len(self.records)

    def arrays(self) -> dict[str, np.ndarray]:
        """``images`` (N, C, H, W, 3) uint8, ``objects`` (N, K, D_obj), ``index`` (N,)."""
        from safetensors.numpy import load_file

        parts = [load_file(str(b.with_suffix(".safetensors"))) for b in self.shards]
        out = {k: np.concatenate([p[k] for p in parts]) for k in ("images", "objects", "index")}
        if len(out["index"]) != len(self.records):
            raise ValueError(f"{self.root}: {len(out['index'])} images but {len(self.records)} records")
        return out

    def source(self, name: str = "vision_language", limit: int | None = None):
        """The data as an ``onetwovla.data.samples.FrameSource`` (one frame per episode, no proprio
        or actions) for ``TrainingSampler``; ``limit`` keeps the first samples."""
        from onetwovla.data.samples import FrameSource

        a = self.arrays()
        anns = self.annotations
        n = len(anns) if limit is None else min(limit, len(anns))
        bounds = np.stack([np.arange(n), np.arange(1, n + 1)], axis=1)
        return FrameSource(
            name=name,
            images=a["images"][:n],
            annotations=list(anns[:n]),
            bounds=bounds,
            objects=a["objects"][:n],
        )

    def texts(self) -> Iterator[str]:
        """Every instruction and reasoning text (for building a tokenizer's corpus)."""
        from onetwovla.data.prompt import prefix_text

        for ann in self.annotations:
            for g in ann.intervals[0].grounding:
                yield prefix_text(g.instruction, (), g.reasoning)
                if g.updated is not None:
                    yield g.updated.render()

    def summary(self) -> dict:
        kinds: dict[str, int] = {}
        types: dict[str, int] = {}
        inter = 0
        for r in self.records:
            kinds[r["kind"]] = kinds.get(r["kind"], 0) + 1
            inter += int(r["interaction"])
            for t in r["types"]:
                types[t] = types.get(t, 0) + 1
        return {"kinds": kinds, "pair_types": types, "interaction_images": inter}
