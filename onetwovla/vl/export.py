"""Vision-language samples as LeRobot episodes: one folder holding robot demonstrations and
synthetic images, so the training recipes co-train through the sampler's mixture ratio
(``sample.vl_ratio``, paper Sec. 3.3, OneTwoVLA-VL) without a second data source.

Each synthetic image becomes a two-frame episode (the image twice) whose annotation is the data layer's
vision-language episode (``EpisodeAnnotation.vision_language``); its proprio and action are zeros
and never supervised (``onetwovla.data.supervision``: vision-language samples train ``[BOR]`` and
the reasoning only). Writing goes through ``DemoWriter``, which costs LeRobot's per-episode
overhead (300 robot + 4,000 synthetic episodes took 11 minutes on the shared two-core machine);
the shard set of :mod:`onetwovla.vl.generator` loads in seconds where a trainer takes it as a
separate source.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np

from onetwovla.data import keys
from onetwovla.data.storage import DemoDataset, DemoWriter
from onetwovla.vl.generator import VLDataset

log = logging.getLogger(__name__)

FRAMES_PER_SAMPLE = 2


def merge_into_dataset(
    robot_root: str | os.PathLike | None,
    vl_root: str | os.PathLike,
    out_root: str | os.PathLike,
    limit: int | None = None,
    commit_every: int = 500,
    progress: Callable[[int], None] | None = None,
) -> dict:
    """Write ``out_root``: the episodes of ``robot_root`` (if given), then up to ``limit``
    vision-language samples of ``vl_root`` as one-frame episodes. The robot folder fixes the
    features (image size, object rows); the vision-language data must match them."""
    vl = VLDataset(vl_root)
    n_vl = len(vl) if limit is None else min(limit, len(vl))
    arrays = vl.arrays()
    anns = vl.annotations
    robot = DemoDataset(robot_root) if robot_root is not None else None
    if robot is not None:
        feats = {
            k: {**v, "shape": tuple(v["shape"])}
            for k, v in robot.features.items()
            if k.startswith("observation.") or k == "action"
        }
        obj = feats.get("observation.objects")
        if obj is not None and tuple(obj["shape"]) != tuple(arrays["objects"].shape[1:]):
            raise ValueError(
                f"{vl_root}: object rows {arrays['objects'].shape[1:]} differ from {robot_root}'s "
                f"{obj['shape']}: generate the vision-language data with the robot data's num_objects"
            )
        for cam in keys.CAMERAS:
            shape = tuple(feats[f"observation.images.{cam}"]["shape"])
            if shape != tuple(arrays["images"].shape[2:]):
                raise ValueError(
                    f"{vl_root}: images {arrays['images'].shape[2:]} differ from {robot_root}'s {shape}"
                )
        fps = robot.fps
    else:
        from onetwovla.data.storage import demo_features

        feats = demo_features(
            int(arrays["images"].shape[2]),
            max_objects=int(arrays["objects"].shape[1]),
            object_dim=int(arrays["objects"].shape[2]),
        )
        fps = 20
    proprio_dim = int(feats["observation.proprio"]["shape"][0])
    action_dim = int(feats["action"]["shape"][0])
    out = Path(out_root)
    w = DemoWriter.create(out, feats, fps=fps, commit_every=commit_every)
    n_robot = 0
    try:
        if robot is not None:
            for ep in robot:
                data = {f"images.{c}": ep.images[c] for c in ep.images}
                data.update(proprio=ep.proprio, action=ep.action)
                if ep.objects is not None:
                    data["objects"] = ep.objects
                w.add_episode(data, ep.annotation, task=ep.task)
                n_robot += 1
                if progress is not None:
                    progress(1)
        # two identical frames per image: LeRobot's statistics of a multi-dimensional feature (the
        # object rows) come out with another shape for one-frame episodes and cannot be aggregated
        t = FRAMES_PER_SAMPLE
        zeros_p = np.zeros((t, proprio_dim), np.float32)
        zeros_a = np.zeros((t, action_dim), np.float32)
        for i in range(n_vl):
            ann = anns[i]
            iv = ann.intervals[0]
            ann = dataclasses.replace(ann, num_frames=t, intervals=(dataclasses.replace(iv, end=t),))
            w.add_episode(
                {
                    "images": np.repeat(arrays["images"][i : i + 1], t, axis=0),
                    "objects": np.repeat(arrays["objects"][i : i + 1], t, axis=0),
                    "proprio": zeros_p,
                    "action": zeros_a,
                },
                ann,
                task=ann.instruction,
            )
            if progress is not None:
                progress(1)
    finally:
        w.close()
    if robot_root is not None and (Path(robot_root) / "collect.json").exists():
        # the evaluator excludes the collection seeds it finds there from its held-out seeds
        shutil.copy2(Path(robot_root) / "collect.json", out / "collect.json")
    log.info("%s: %d robot + %d vision-language episodes", out, n_robot, n_vl)
    return {"root": str(out), "robot_episodes": n_robot, "vision_language_episodes": n_vl}
