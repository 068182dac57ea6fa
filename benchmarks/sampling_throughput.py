"""Training-sample throughput of ``onetwovla.data.samples.TrainingSampler`` (two 64x64 cameras).

Builds synthetic long-horizon / question / intervention / grounding episodes plus vision-language
images in memory, then times ``sampler.sample(batch_size)`` (supervision rules, token lookup, image,
object, proprio-history and action-chunk gathers from the memmapped TorchRL storage).

    python benchmarks/sampling_throughput.py [--episodes 60] [--batch-size 64] [--seconds 5] [--threads 1]
"""

from __future__ import annotations

import argparse
import os
import platform
import shlex
import sys
import time

import numpy as np
import torch

from onetwovla.data.samples import FrameSource, SampleConfig, TrainingSampler
from onetwovla.data.synthetic import (
    grounding_annotation,
    long_horizon_annotation,
    random_frames,
    vision_language_annotation,
)
from onetwovla.data.tokenizer import OneTwoTokenizer


def build(episodes: int, frames: int, image_size: int, seed: int):
    rng = np.random.default_rng(seed)
    anns, arrays = [], []
    kinds = (None, "question", "intervention", "grounding")
    for ep in range(episodes):
        kind = kinds[ep % len(kinds)]
        n = frames + int(rng.integers(-10, 10))
        ann = grounding_annotation(ep, n) if kind == "grounding" else long_horizon_annotation(ep, n, kind)
        anns.append(ann)
        arrays.append(random_frames(n, rng, image_size=image_size))
    robot = FrameSource.from_episodes("robot", arrays, anns)
    vl_anns = [vision_language_annotation(i, 1) for i in range(200)]
    vl_arrays = [
        {k: v for k, v in random_frames(1, rng, image_size=image_size).items() if k in ("images", "objects")}
        for _ in vl_anns
    ]
    vl = FrameSource.from_episodes("vl", vl_arrays, vl_anns)
    corpus = [a.instruction for a in anns] + [
        iv.updated.render() for a in anns for iv in a.intervals if iv.updated is not None
    ]
    return robot, vl, OneTwoTokenizer.build(corpus, vocab_size=600)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=60)
    p.add_argument("--frames", type=int, default=120, help="mean frames per episode")
    p.add_argument("--image-size", type=int, default=64)
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--vl-ratio", type=float, default=0.2)
    p.add_argument("--seconds", type=float, default=5.0)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)

    t0 = time.perf_counter()
    robot, vl, tok = build(args.episodes, args.frames, args.image_size, args.seed)
    sampler = TrainingSampler([robot, vl], tok, SampleConfig(vl_ratio=args.vl_ratio, seed=args.seed))
    setup = time.perf_counter() - t0
    for _ in range(20):  # warm-up: fills the token cache and the page cache
        sampler.sample(args.batch_size)
    n_batches, n_samples = 0, 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < args.seconds:
        sampler.sample(args.batch_size)
        n_batches += 1
        n_samples += args.batch_size
    dt = time.perf_counter() - t0
    batch = sampler.sample(args.batch_size)

    print(f"command: {shlex.join([os.path.basename(sys.executable), *sys.argv])}")
    print(
        f"machine: {platform.node()} | {platform.processor() or platform.machine()} | "
        f"{os.cpu_count()} CPUs visible | load avg {', '.join(f'{x:.2f}' for x in os.getloadavg())} | "
        f"torch {torch.__version__}, {torch.get_num_threads()} thread(s)"
    )
    print(
        f"data: {len(sampler)} frames ({sampler.num_robot_frames} robot, "
        f"{sampler.num_vl_frames} vision-language), "
        f"2 cameras {args.image_size}x{args.image_size}, vl_ratio {args.vl_ratio}, setup {setup:.1f} s"
    )
    shapes = ", ".join(f"{k} {tuple(v.shape)}" for k, v in batch.items() if v.ndim > 1)
    print(f"batch: {shapes}")
    print(
        f"throughput: {n_samples / dt:,.0f} samples/s ({n_batches / dt:.1f} batches/s of {args.batch_size}, "
        f"{1000 * dt / n_batches:.2f} ms/batch)"
    )


if __name__ == "__main__":
    main()
