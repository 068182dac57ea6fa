"""Annotate a user's LeRobot dataset folder in place and export the authors' ``cot.json``
(paper Sec. 3.2: the two-stage pipeline; the public code reads its reasoning from ``cot.json``).

Reading needs only the parquet frames: proprio (``observation.proprio`` as written here, or LeRobot's
usual ``observation.state``), ``action``, the episode and frame indices, and, where an annotator or
captioner looks at them, the camera images and object rows. The annotation is written where the
data layer keeps it (``meta/onetwovla/annotations.jsonl``, so ``onetwovla.data.storage.DemoDataset``
and the training sampler read it) and, optionally, as ``cot.json``.
"""

from __future__ import annotations

import io
import json
import logging
import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from onetwovla.annotate.assemble import assemble
from onetwovla.annotate.captioners import Captioner, FixedCaptioner
from onetwovla.annotate.intervals import EpisodeView, GripperPauseAnnotator, IntervalAnnotator
from onetwovla.annotate.plan import PlanSpec
from onetwovla.data import storage
from onetwovla.data.annotation import EpisodeAnnotation, save_cot, write_annotations_jsonl

log = logging.getLogger(__name__)

PROPRIO_KEYS = (storage.PROPRIO, "observation.state")


@dataclass
class FolderReader:
    """Per-episode arrays of a LeRobot v3 folder, read straight from its parquet files.

    ``images``: decode the image columns (PNG bytes) for annotators / captioners that look at them.
    """

    root: Path
    proprio_key: str | None = None
    images: bool = False
    _cols: dict = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        import pyarrow.parquet as pq

        self.root = Path(self.root)
        info = self.root / "meta" / "info.json"
        if not info.exists():
            raise FileNotFoundError(f"{self.root}: not a LeRobot dataset (missing meta/info.json)")
        self.info = json.loads(info.read_text())
        feats = self.info.get("features", {})
        if self.proprio_key is None:
            self.proprio_key = next((k for k in PROPRIO_KEYS if k in feats), None)
        if self.proprio_key is None or self.proprio_key not in feats:
            raise KeyError(
                f"{self.root}: no proprio feature (looked for {self.proprio_key or PROPRIO_KEYS}; "
                f"features: {sorted(feats)})"
            )
        self.cameras = tuple(
            k[len(storage.IMAGE_PREFIX) :]
            for k in feats
            if k.startswith(storage.IMAGE_PREFIX) and feats[k]["dtype"] == "image"
        )
        files = sorted((self.root / "data").rglob("*.parquet"))
        if not files:
            raise FileNotFoundError(f"{self.root}: no data parquet files")
        want = [self.proprio_key, "episode_index", "frame_index", "index"]
        want += [k for k in (storage.ACTION, storage.OBJECTS) if k in feats]
        if self.images:
            want += [storage.image_key(c) for c in self.cameras]
        tables = [pq.read_table(f, columns=[c for c in want if c in pq.read_schema(f).names]) for f in files]
        for name in want:
            chunks = [t.column(name) for t in tables if name in t.column_names]
            if chunks:
                self._cols[name] = [x for ch in chunks for x in ch.to_pylist()]
        order = np.argsort(np.asarray(self._cols["index"]), kind="stable")
        self._order = order
        self._episode = np.asarray(self._cols["episode_index"], np.int64)[order]

    def _array(self, name: str, rows: np.ndarray, dtype=np.float32) -> np.ndarray | None:
        if name not in self._cols:
            return None
        col = self._cols[name]
        return np.asarray([col[i] for i in self._order[rows]], dtype=dtype)

    @property
    def episodes(self) -> list[int]:
        return sorted(set(self._episode.tolist()))

    def view(self, episode: int) -> EpisodeView:
        rows = np.flatnonzero(self._episode == episode)
        if len(rows) == 0:
            raise KeyError(f"{self.root}: no episode {episode}")
        imgs: dict[str, np.ndarray] = {}
        if self.images:
            from PIL import Image

            for cam in self.cameras:
                col = self._cols.get(storage.image_key(cam))
                if col is None:
                    continue
                imgs[cam] = np.stack(
                    [
                        np.asarray(Image.open(io.BytesIO(col[i]["bytes"])).convert("RGB"))
                        for i in self._order[rows]
                    ]
                )
        return EpisodeView(
            episode=int(episode),
            proprio=self._array(self.proprio_key, rows),
            action=self._array(storage.ACTION, rows),
            images=imgs,
            objects=self._array(storage.OBJECTS, rows),
        )

    def __iter__(self) -> Iterator[EpisodeView]:
        for e in self.episodes:
            yield self.view(e)


def annotate_views(
    views: Sequence[EpisodeView] | Iterator[EpisodeView],
    plan: PlanSpec,
    annotator: IntervalAnnotator | None = None,
    captioner: Captioner | None = None,
    progress: Callable[[int], None] | None = None,
) -> list[EpisodeAnnotation]:
    """Stage 1 then stage 2 for every episode."""
    annotator = annotator or GripperPauseAnnotator()
    captioner = captioner or FixedCaptioner()
    out = []
    for v in views:
        points = annotator.annotate(v, plan)
        out.append(assemble(v, plan, points, captioner))
        if progress is not None:
            progress(1)
    return out


def write_annotations(root: str | os.PathLike, annotations: Sequence[EpisodeAnnotation]) -> Path:
    """Store ``annotations`` inside the dataset folder where the data layer reads them.

    A folder written by ``DemoWriter`` keeps its commit record; a plain LeRobot folder gets one
    (``storage`` treats a folder with annotations but no commit as a crashed writer)."""
    root = Path(root)
    info = json.loads((root / "meta" / "info.json").read_text())
    n_eps = int(info["total_episodes"])
    if len(annotations) != n_eps:
        raise ValueError(f"{root}: {len(annotations)} annotations for {n_eps} episodes")
    had_commit = storage.read_commit(root) is not None if (root / storage.OURS).exists() else False
    path = root / storage.ANNOTATIONS
    write_annotations_jsonl(path, annotations)
    if not had_commit:
        storage._write_commit(root, n_eps, int(info["total_frames"]))
    return path


def annotate_folder(
    root: str | os.PathLike,
    plan: PlanSpec,
    annotator: IntervalAnnotator | None = None,
    captioner: Captioner | None = None,
    cot: str | os.PathLike | None = None,
    proprio_key: str | None = None,
    needs_images: bool = False,
    progress: Callable[[int], None] | None = None,
    write: bool = True,
) -> list[EpisodeAnnotation]:
    """Annotate every episode of the LeRobot folder ``root`` (module docstring); ``cot`` also writes
    the authors' ``cot.json`` there."""
    reader = FolderReader(Path(root), proprio_key=proprio_key, images=needs_images)
    anns = annotate_views(iter(reader), plan, annotator, captioner, progress)
    if write:
        write_annotations(root, anns)
    if cot is not None:
        save_cot(cot, anns)
    return anns
