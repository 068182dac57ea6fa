"""Simulation throughput: env steps/s through TorchRL's GymEnv with two 64x64 cameras, and the time
to collect 100 Hotpot expert episodes (rollouts alone, and written as a LeRobot dataset: with the
writer's batched image embedding, with LeRobot's row-by-row one, and without camera frames).

    MUJOCO_GL=egl python benchmarks/env_throughput.py [--steps 2000] [--episodes 100] [--workers 2]
        [--pictures docs/images]

``--pictures DIR`` also writes ``DIR/<task>.png``: the base and wrist camera views at the first
frame and mid-episode, upscaled four times.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import platform
import shlex
import sys
import tempfile
import time

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np  # noqa: E402
import torch  # noqa: E402


def machine() -> str:
    cpu = platform.processor() or "?"
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    load = os.getloadavg() if hasattr(os, "getloadavg") else ("?",)
    return (
        f"{platform.node()} | {cpu} | {os.cpu_count()} cores | load {load[0]:.2f} | python "
        f"{platform.python_version()} | torch {torch.__version__}"
    )


def torchrl_steps_per_s(task: str, steps: int) -> tuple[float, float]:
    import gymnasium as gym
    from torchrl.envs import GymEnv

    import onetwovla.envs

    env = GymEnv(onetwovla.envs.env_id(task))
    env.set_seed(0)
    env.rollout(50, break_when_any_done=False)  # warm-up (renderer creation)
    t = time.perf_counter()
    env.rollout(steps, break_when_any_done=False)
    wrapped = steps / (time.perf_counter() - t)
    raw = gym.make(onetwovla.envs.env_id(task))
    raw.reset(seed=0)
    rng = np.random.default_rng(0)
    acts = [raw.action_space.sample() for _ in range(steps)]
    del rng
    t = time.perf_counter()
    for a in acts:
        _, _, term, trunc, _ = raw.step(a)
        if term or trunc:
            raw.reset()
    return wrapped, steps / (time.perf_counter() - t)


def _one(seed: int) -> int:
    import gymnasium as gym

    import onetwovla.envs  # noqa: F401
    from onetwovla.envs.rollout import run_expert

    torch.set_num_threads(1)
    env = _one.env = getattr(_one, "env", None) or gym.make("onetwovla/Hotpot-v0")
    d = run_expert(env, seed=seed)
    return d.num_frames if d.success else -d.num_frames


def rollouts(episodes: int, workers: int) -> tuple[float, int, int]:
    t = time.perf_counter()
    if workers > 1:
        with mp.get_context("spawn").Pool(workers) as pool:
            out = pool.map(_one, range(episodes))
    else:
        out = [_one(s) for s in range(episodes)]
    return time.perf_counter() - t, sum(abs(x) for x in out), sum(x > 0 for x in out)


def dataset(episodes: int, workers: int, lerobot_embedding: bool = False, cameras: bool = True) -> float:
    """Seconds to collect ``episodes`` into a dataset; ``lerobot_embedding``: with LeRobot's own
    row-by-row image embedding instead of the writer's batched one (the same files); ``cameras``:
    False stores no camera frames (``onetwovla-collect cameras=false``, the main job in object mode)."""
    import contextlib

    from onetwovla.cli.collect import CollectConfig, collect
    from onetwovla.data import storage

    try:
        import datasets

        datasets.disable_progress_bars()
    except ImportError:
        pass
    batched = storage._batched_image_embedding
    if lerobot_embedding:
        storage._batched_image_embedding = contextlib.nullcontext
    try:
        with tempfile.TemporaryDirectory() as tmp:
            t = time.perf_counter()
            collect(
                CollectConfig(
                    task="Hotpot",
                    episodes=episodes,
                    root=f"{tmp}/hotpot",
                    seed=0,
                    workers=workers,
                    cameras=cameras,
                )
            )
            return time.perf_counter() - t
    finally:
        storage._batched_image_embedding = batched


def pictures(folder: str, scale: int = 4) -> list[str]:
    import gymnasium as gym
    import imageio.v3 as iio

    import onetwovla.envs
    from onetwovla.envs.experts import make_expert

    os.makedirs(folder, exist_ok=True)
    written = []
    for task in onetwovla.envs.TASKS:
        env = gym.make(onetwovla.envs.env_id(task))
        obs, _ = env.reset(seed=1)
        expert = make_expert(env, seed=1)
        first = np.concatenate([obs["base_image"], obs["wrist_image"]], axis=1)
        stop = {"Hotpot": 45, "Cocktail": 40, "TomatoEgg": 45}.get(task, 16)
        for _ in range(stop):
            obs, *_ = env.step(expert.act(obs))
        later = np.concatenate([obs["base_image"], obs["wrist_image"]], axis=1)
        grid = np.concatenate([first, np.full((2, first.shape[1], 3), 255, np.uint8), later], axis=0)
        grid = grid.repeat(scale, axis=0).repeat(scale, axis=1)
        path = os.path.join(folder, f"{task.lower()}.png")
        iio.imwrite(path, grid)
        written.append(path)
    return written


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--skip-dataset", action="store_true", help="time the rollouts only")
    p.add_argument("--pictures", default=None, help="folder for the per-task camera pictures")
    args = p.parse_args()
    torch.set_num_threads(1)
    print("command:", " ".join(shlex.quote(a) for a in [sys.executable, *sys.argv]))
    print("machine:", machine())
    wrapped, raw = torchrl_steps_per_s("Hotpot", args.steps)
    print(
        f"Hotpot env steps/s, two 64x64 cameras: {wrapped:.0f} through torchrl GymEnv, "
        f"{raw:.0f} raw gymnasium"
    )
    dt, frames, ok = rollouts(args.episodes, args.workers)
    print(
        f"{args.episodes} Hotpot expert episodes ({frames} frames, {ok} successful), {args.workers} workers: "
        f"{dt:.1f} s rollouts ({frames / dt:.0f} frames/s)"
    )
    if not args.skip_dataset:
        dt = dataset(args.episodes, args.workers)
        dt_rows = dataset(args.episodes, args.workers, lerobot_embedding=True)
        dt_bare = dataset(args.episodes, args.workers, cameras=False)
        print(
            f"{args.episodes} Hotpot expert episodes written as a LeRobot dataset with annotations: "
            f"{dt:.1f} s; {dt_rows:.1f} s with LeRobot's row-by-row image embedding ({dt / dt_rows:.2f}x); "
            f"{dt_bare:.1f} s without camera frames, none rendered ({dt_bare / dt:.2f}x)"
        )
    if args.pictures:
        for path in pictures(args.pictures):
            print("wrote", path)


if __name__ == "__main__":
    main()
