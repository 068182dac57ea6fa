"""Pipeline throughput: env steps/s, collector frames/s with the policy, sampler samples/s.

* env: every task's gymnasium env stepped by its scripted expert (two 64 px cameras rendered per
  step, as the policies and the collection CLI see them); steps/s of ``env.step`` alone and of
  expert + step.
* collector: ``torchrl.collectors.Collector`` over a ``SerialEnv`` of two envs built as the
  evaluator builds them (``onetwovla.policy.env.make_env``), driven by (a) a zero-action policy
  (env + collector cost only), (b) the flat policy and (c) the OneTwoVLA policy (Algorithm 1) on
  the tiny object-token model. The model is freshly initialised unless ``--run-dir`` names a
  trained run; an untrained model decodes its reasoning to the token bound (no [EOS]), so (c) is
  a lower bound on what a trained policy reaches.
* sampler: ``TrainingSampler.sample(batch)`` on synthetic episodes (``sampling_throughput.build``).

    .venv/bin/python benchmarks/pipeline_throughput.py [--task Hotpot] [--frames 256] [--threads 1]
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import time
import warnings
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import torch  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_common import Report, header_lines  # noqa: E402


def env_rates(tasks: list[str], steps: int, seed: int) -> list[list[object]]:
    import gymnasium as gym

    from onetwovla.envs import env_id
    from onetwovla.envs.experts import make_expert

    rows = []
    for task in tasks:
        env = gym.make(env_id(task))
        obs, _ = env.reset(seed=seed)
        expert = make_expert(env, seed=seed)
        t_step = t_all = 0.0
        n = episodes = 0
        while n < steps:
            t0 = time.perf_counter()
            action = expert.act(obs)
            t1 = time.perf_counter()
            obs, _, term, trunc, _ = env.step(action)
            t2 = time.perf_counter()
            t_step += t2 - t1
            t_all += t2 - t0
            n += 1
            if term or trunc:
                episodes += 1
                obs, _ = env.reset(seed=seed + episodes)
                expert = make_expert(env, seed=seed + episodes)
        env.close()
        rows.append([task, n, f"{n / t_step:.0f}", f"{n / t_all:.0f}", episodes])
    return rows


def _policy(method: str, task: str, run_dir: Path | None):
    """(policy, layout, label) for ``method`` in none / flat / onetwovla."""
    import gymnasium as gym

    from onetwovla.envs import env_id
    from onetwovla.envs.catalogue import NUM_CATEGORIES
    from onetwovla.policy import ModelBackend, OneTwoPolicy, PolicyConfig, StateLayout

    if run_dir is not None:
        from onetwovla.eval.recipe import load_backend
        from onetwovla.train.checkpoint import deployable_model_dir

        backend, _ = load_backend(deployable_model_dir(run_dir), {"max_reasoning_tokens": 160})
        label = f"trained ({run_dir})"
    else:
        from onetwovla.data.tokenizer import OneTwoTokenizer
        from onetwovla.envs.annotate import annotate
        from onetwovla.envs.rollout import run_expert
        from onetwovla.modules import OneTwoVLA, OneTwoVLAConfig
        from onetwovla.train.recipe import build_tokenizer, corpus

        env = gym.make(env_id(task))
        ann = annotate(run_expert(env, 0))
        obs_space = env.observation_space
        env.close()
        tok: OneTwoTokenizer = build_tokenizer("phrase", corpus([ann]) * 4, 1024)
        K, D = obs_space["objects"].shape
        cfg = OneTwoVLAConfig.tiny(
            max_objects=K,
            object_dim=D,
            num_object_categories=NUM_CATEGORIES,
            image_size=obs_space["base_image"].shape[0],
            max_prefix_len=160,
        ).with_tokenizer(tok)
        torch.manual_seed(0)
        backend = ModelBackend(OneTwoVLA(cfg), tok, max_reasoning_tokens=160)
        label = "freshly initialised tiny (objects)"
    mc = backend.cfg
    pcfg = PolicyConfig(method="flat" if method == "flat" else "onetwovla")
    layout = StateLayout.for_model(mc, pcfg)
    if method == "none":
        from onetwovla.eval.expert import NullPolicy

        return NullPolicy(mc.action_dim), layout, "zero actions"
    return OneTwoPolicy(backend, pcfg, layout), layout, label


def collector_rate(method: str, task: str, frames: int, run_dir: Path | None) -> list[object]:
    from functools import partial

    from torchrl.collectors import Collector
    from torchrl.envs import SerialEnv

    from onetwovla.data.keys import BOR
    from onetwovla.envs import env_id
    from onetwovla.eval.evaluator import EVAL_SEED_BASE
    from onetwovla.policy import layout as L
    from onetwovla.policy.env import make_env

    policy, layout, label = _policy(method, task, run_dir)
    n_envs = 2
    seeds = [[EVAL_SEED_BASE + j + 2 * i for i in range(64)] for j in range(n_envs)]
    env = SerialEnv(n_envs, [partial(make_env, env_id(task), layout, seeds=s) for s in seeds])
    per_batch = n_envs * 32
    collector = Collector(
        env,
        policy,
        frames_per_batch=per_batch,
        total_frames=frames + per_batch,
        auto_register_policy_transforms=False,
    )
    n, t0, reasoning = 0, None, 0
    try:
        for i, batch in enumerate(collector):
            if i == 0:  # the first batch includes env construction and warm-up
                t0 = time.perf_counter()
                continue
            n += batch.numel()
            if L.DECISION in batch.keys():
                reasoning += int((batch[L.DECISION] == BOR).sum())
    finally:
        collector.shutdown()
    dt = time.perf_counter() - t0
    return [method, label, n, f"{n / dt:.1f}", reasoning if method == "onetwovla" else "-"]  # BOR frames


def sampler_rate(batch_size: int, seconds: float) -> list[object]:
    from sampling_throughput import build

    from onetwovla.data.samples import SampleConfig, TrainingSampler

    robot, vl, tok = build(episodes=40, frames=120, image_size=64, seed=0)
    sampler = TrainingSampler([robot, vl], tok, SampleConfig(vl_ratio=0.2, seed=0))
    for _ in range(5):
        sampler.sample(batch_size)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        sampler.sample(batch_size)
        n += batch_size
    dt = time.perf_counter() - t0
    return [batch_size, n, f"{n / dt:.0f}", f"{1e3 * dt / (n / batch_size):.1f}"]


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tasks", nargs="+", default=["Hotpot", "Cocktail", "TomatoEgg", "GroundingSingle"])
    p.add_argument("--task", default="Hotpot", help="task of the collector runs")
    p.add_argument("--env-steps", type=int, default=400)
    p.add_argument("--frames", type=int, default=256, help="timed collector frames per policy")
    p.add_argument("--methods", nargs="+", default=["none", "flat", "onetwovla"])
    p.add_argument("--run-dir", type=Path, default=None, help="trained run (default: fresh model)")
    p.add_argument("--batch-size", type=int, default=32, help="sampler batch")
    p.add_argument("--seconds", type=float, default=5.0, help="sampler timing window")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--out-dir", type=Path, default=None)
    p.add_argument("--tiny", action="store_true", help="smoke mode: one task, few steps")
    args = p.parse_args(argv)
    if args.tiny:
        args.tasks, args.env_steps, args.frames, args.seconds = args.tasks[:1], 50, 64, 1.0
    torch.set_num_threads(args.threads)
    logging.getLogger("onetwovla").setLevel(logging.ERROR)
    warnings.filterwarnings("ignore")

    rep = Report("pipeline_throughput", args.out_dir)
    rep.add(
        *header_lines(
            "Pipeline throughput (envs, collector with the policy, training sampler)", ["torchrl", "mujoco"]
        )
    )
    rep.add("", "## Envs (scripted expert, two 64 px cameras rendered per step)")
    rep.table(
        ["task", "steps", "env.step/s", "expert + step /s", "episodes ended"],
        env_rates(args.tasks, args.env_steps, seed=0),
    )
    rep.add(f"## Collector ({args.task}, SerialEnv of 2 envs, batches of 64 frames, first batch untimed)")
    rows = [collector_rate(m, args.task, args.frames, args.run_dir) for m in args.methods]
    rep.table(["policy", "model", "frames", "frames/s", "frames spent reasoning ([BOR])"], rows)
    rep.add("## Training sampler (synthetic episodes, two 64 px cameras)")
    rep.table(
        ["batch", "samples", "samples/s", "ms per batch"], [sampler_rate(args.batch_size, args.seconds)]
    )
    rep.write()


if __name__ == "__main__":
    main()
