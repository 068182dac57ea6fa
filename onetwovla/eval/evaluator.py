"""Collector-based evaluation on held-out seeds (paper Sec. 4 metrics).

``evaluate`` runs ``episodes`` episodes of one task with ``num_envs`` envs side by side in a
``SerialEnv`` driven by ``torchrl.collectors.Collector``. Episode ``i`` uses seed
``seed_base + i``; the default base (10**6) is disjoint from the collection seeds of
``onetwovla-collect`` (which start at its ``seed``, far below), and ``exclude_seeds`` checks it.
The first ``videos`` episodes are written as mp4 with the reasoning and decision on each frame.
A policy that reads no camera (object tokens) gets blank camera frames in the other episodes:
the env renders only the episodes that are recorded.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import gymnasium as gym
from torchrl.collectors import Collector
from torchrl.envs import SerialEnv

from onetwovla.data import keys
from onetwovla.eval.episodes import COUNTERS, REFERENCE_TYPES, EpisodeEvents, EpisodeResult, steps_in_place
from onetwovla.eval.report import summarize
from onetwovla.eval.video import annotate, write_mp4
from onetwovla.policy import layout as L
from onetwovla.policy.env import make_env
from onetwovla.policy.text import decode_text

log = logging.getLogger(__name__)

EVAL_SEED_BASE = 1_000_000


@dataclass(frozen=True)
class EvalConfig:
    task: str
    """Task name (``onetwovla.envs.TASKS``) or a full gymnasium id."""
    episodes: int = 10
    seed_base: int = EVAL_SEED_BASE
    num_envs: int = 2
    env_kwargs: dict = field(default_factory=dict)
    """Task switches (e.g. ``misalign_prob``, ``interaction``)."""
    max_steps: int | None = None
    """Override the task's episode step limit."""
    videos: int = 2
    fps: float = 20.0
    timing: str = "sequential"
    """``sequential``: the robot stands still while the model reasons (OneTwoVLA, flat);
    ``parallel``: reasoning runs alongside acting (dual-system)."""
    exclude_seeds: tuple[int, ...] = ()
    """Env seeds of the training data (see :func:`collection_seeds`): never evaluated on."""

    def __post_init__(self) -> None:
        if self.episodes < 1 or self.num_envs < 1:
            raise ValueError(f"episodes ({self.episodes}) and num_envs ({self.num_envs}) must be >= 1")
        if self.timing not in ("sequential", "parallel"):
            raise ValueError(f"EvalConfig.timing must be sequential or parallel, got {self.timing!r}")

    @property
    def seeds(self) -> list[int]:
        """The first ``episodes`` integers from ``seed_base`` that no training episode used."""
        excluded = set(self.exclude_seeds)
        seeds, s = [], self.seed_base
        while len(seeds) < self.episodes:
            if s not in excluded:
                seeds.append(s)
            s += 1
        return seeds

    @property
    def env_id(self) -> str:
        if "/" in self.task:
            return self.task
        from onetwovla.envs import env_id

        return env_id(self.task)


def collection_seeds(dataset_dir: str | Path) -> tuple[int, ...]:
    """Every env seed ``onetwovla-collect`` may have used for the episodes of ``dataset_dir``
    (all attempts of each episode, from its ``collect.json``); empty when there is no such file."""
    import json

    marker = Path(dataset_dir) / "collect.json"
    if not marker.is_file():
        return ()
    from onetwovla.cli.collect import episode_variant
    from onetwovla.data.storage import read_commit

    c = json.loads(marker.read_text())
    commit = read_commit(dataset_dir) or {}
    n = int(commit.get("episodes", 0))
    out: set[int] = set()
    # episode i's seeds depend on (seed, i) only; skipped episodes make indices run past n
    for i in range(2 * n + 16):
        _, seeds = episode_variant(
            c["task"], int(c["seed"]), i, float(c["failures"]), float(c["interaction"])
        )
        out.update(seeds)
    return tuple(sorted(out))


class CamerasOnlyFor(gym.Wrapper):
    """Render the cameras only in the episodes of ``seeds`` (blank frames in the others).

    For policies that read no camera: the images then only feed the videos, and rendering the two
    cameras is about a quarter of an object-mode evaluation step (Hotpot, 4 envs: 13.2 against
    17.5 s for 4 episodes of 200 steps). An env made with ``render_cameras=False`` stays blank."""

    def __init__(self, env: gym.Env, seeds: Sequence[int]) -> None:
        super().__init__(env)
        self.seeds = frozenset(int(s) for s in seeds)
        self._render = bool(getattr(env.unwrapped, "render_cameras", True))

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if hasattr(self.env.unwrapped, "render_cameras"):
            self.env.unwrapped.render_cameras = self._render and seed is not None and int(seed) in self.seeds
        return self.env.reset(seed=seed, options=options)


def _episode_env(
    cfg: EvalConfig,
    layout: L.StateLayout,
    seeds: Sequence[int],
    wrappers: Sequence[Callable[[gym.Env], gym.Env]] = (),
):
    kwargs = dict(cfg.env_kwargs)
    if cfg.max_steps is not None:
        kwargs["max_episode_steps"] = cfg.max_steps
    return make_env(
        cfg.env_id,
        layout,
        seeds=seeds,
        env_kwargs=kwargs,
        info_keys=["success", "episode_seed", *COUNTERS],
        gym_wrappers=[*wrappers, EpisodeEvents],
    )


def evaluate(
    policy,
    layout: L.StateLayout,
    cfg: EvalConfig,
    *,
    out_dir: str | Path | None = None,
    name: str = "policy",
    wrappers: Sequence[Callable[[gym.Env], gym.Env]] = (),
    progress: bool = False,
) -> tuple[dict, list[EpisodeResult]]:
    """Run the held-out episodes; returns ``(summary, episode results)`` and writes videos."""
    seeds = cfg.seeds
    n_envs = min(cfg.num_envs, len(seeds))
    per_env = [seeds[j::n_envs] for j in range(n_envs)]
    want = set(seeds)
    video_seeds = set(seeds[: cfg.videos]) if out_dir is not None else set()
    if not layout.use_images:  # the frames only feed the videos
        wrappers = [*wrappers, partial(CamerasOnlyFor, seeds=video_seeds)]
    # without shared buffers SerialEnv stacks the envs' outputs instead of copying every key into a
    # preallocated tensordict: the same episodes, 8-11% less evaluation time (Hotpot, 2 envs)
    env = SerialEnv(
        n_envs, [partial(_episode_env, cfg, layout, s, wrappers) for s in per_env], use_buffers=False
    )
    results: dict[int, EpisodeResult] = {}
    traces: dict[int, list] = {j: [] for j in range(n_envs)}
    said: dict[int, list] = {j: [] for j in range(n_envs)}  # each episode's reasoning steps
    steps = [0] * n_envs
    held = [0] * n_envs
    path: dict[int, list] = {j: [] for j in range(n_envs)}  # each episode's proprio, step by step
    current_seed = [per_env[j][0] for j in range(n_envs)]
    collector = Collector(
        env, policy, frames_per_batch=n_envs * 32, total_frames=-1, auto_register_policy_transforms=False
    )
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(seeds), desc=f"eval {name} {cfg.task}", dynamic_ncols=True)
    t0 = time.perf_counter()
    frames, max_frames = 0, len(seeds) * (cfg.max_steps or 2000) * 2 + 1000
    try:
        for batch in collector:
            nxt = batch["next"]
            T = batch.shape[1]
            has_decision = L.DECISION in batch.keys(True)
            proprio = nxt[L.OBS_PROPRIO].numpy()
            for j in range(n_envs):
                for t in range(T):
                    steps[j] += 1
                    held[j] += int(batch[L.HOLDING][j, t])
                    path[j].append(proprio[j, t])
                    if current_seed[j] in video_seeds:
                        traces[j].append(_trace_row(batch, j, t, steps[j] - 1))
                    if has_decision and int(batch[L.DECISION][j, t]) == keys.BOR:
                        td = batch[j, t]
                        text = decode_text(td[L.REASONING], td[L.REASONING_LEN])
                        said[j].append({"step": steps[j] - 1, "text": text})
                    if not bool(nxt["done"][j, t]):
                        continue
                    seed = int(nxt["episode_seed"][j, t])
                    if seed in want and seed not in results:
                        res = _result(cfg, nxt, j, t, steps[j], held[j], steps_in_place(path[j]))
                        res.reasoning = said[j]
                        if seed in video_seeds and traces[j]:
                            res.video = str(
                                write_mp4(
                                    Path(out_dir)
                                    / "videos"
                                    / f"{name}_{cfg.task.replace('/', '_')}_seed{seed}.mp4",
                                    [r.pop("frame") for r in traces[j]],
                                    fps=int(cfg.fps),
                                )
                            )
                            res.trace = traces[j]
                        results[seed] = res
                        if bar is not None:
                            bar.update(1)
                    steps[j], held[j], path[j], traces[j], said[j] = 0, 0, [], [], []
                    k = per_env[j].index(seed) + 1 if seed in per_env[j] else len(per_env[j])
                    current_seed[j] = per_env[j][k] if k < len(per_env[j]) else -1
            if len(results) >= len(seeds):
                break
            frames += batch.numel()
            if frames > max_frames:
                missing = sorted(want - set(results))
                raise RuntimeError(
                    f"evaluation of {cfg.task} ran {frames} steps without finishing the episodes "
                    f"of seeds {missing[:5]}: are the episodes bounded by a step limit?"
                )
    finally:
        collector.shutdown()
        if bar is not None:
            bar.close()
    ordered = [results[s] for s in seeds]
    summary = summarize(ordered)
    summary["eval_wall_s"] = time.perf_counter() - t0
    summary["seeds"] = [seeds[0], seeds[-1]]
    return summary, ordered


def _trace_row(batch, j: int, t: int, step: int) -> dict:
    td = batch[j, t]
    imgs = [td["base_image"].numpy(), td["wrist_image"].numpy()] if "base_image" in td.keys() else []
    reasoning = decode_text(td[L.REASONING], td[L.REASONING_LEN])
    utter = decode_text(td[L.UTTERANCE], td[L.UTTERANCE_OUT_LEN])
    decision = int(td[L.DECISION])
    row = {"step": step, "decision": decision, "utterance": utter}
    row["frame"] = annotate(imgs, step, decision, reasoning, utter) if imgs else None
    if decision == 1:
        row["reasoning"] = reasoning
    return row


def _result(cfg: EvalConfig, nxt, j: int, t: int, steps: int, held: int, still: int) -> EpisodeResult:
    g = lambda k: nxt[k][j, t]  # noqa: E731
    ref = int(g("ev.reference_type"))
    reasoning_time = float(g(L.REASONING_TIME))
    run_time = steps / cfg.fps
    if cfg.timing == "sequential":
        # the simulator held still for `held` steps; the modelled latency is what the robot waits
        completion = run_time + max(0.0, reasoning_time - held / cfg.fps)
    else:
        completion = run_time
    success = bool(g("ev.success")) or bool(g("success"))
    interactions = int(g("ev.interactions"))
    close_mm = int(g("ev.close_target_mm"))
    closed = close_mm >= 0  # the first-close counters are set together (EpisodeEvents)
    toward = int(g("ev.close_toward"))  # -1: no close, or a close without a direction across
    return EpisodeResult(
        task=cfg.task,
        seed=int(g("episode_seed")),
        success=success,
        steps=steps,
        subtasks=int(g("ev.subtasks")),
        failures=int(g("ev.failures")),
        recovered=int(g("ev.recovered")),
        error_streaks=int(g("ev.error_streaks")),
        streaks_recovered=int(g("ev.streaks_recovered")),
        interactions=interactions,
        interactions_handled=interactions if success else 0,
        interactions_followed=min(interactions, int(g("ev.requests_followed"))),
        questions=int(g("ev.questions")),
        answers=int(g("ev.answers")),
        reference_type=REFERENCE_TYPES[ref] if ref >= 0 else None,
        first_close_cm=close_mm / 10.0 if closed else None,
        first_close_on_target=bool(g("ev.close_on_target")) if closed else None,
        first_close_step=int(g("ev.close_step")) if closed else None,
        first_close_xy_cm=int(g("ev.close_xy_mm")) / 10.0 if closed else None,
        first_close_above_cm=int(g("ev.close_above_mm")) / 10.0 if closed else None,
        first_close_toward=bool(toward) if toward >= 0 else None,
        first_close_toward_chance=int(g("ev.close_toward_chance_pm")) / 1000.0 if toward >= 0 else None,
        num_reasoning=int(g(L.NUM_REASONING)),
        num_unparseable=int(g(L.NUM_UNPARSEABLE)),
        num_truncated=int(g(L.NUM_TRUNCATED)),
        num_forced_act=int(g(L.NUM_FORCED_ACT)),
        claimed_finished=bool(g(L.FINISHED)),
        still_at_end=still,
        reasoning_time_s=reasoning_time,
        reasoning_wall_s=float(g(L.REASONING_WALL)),
        completion_time_s=completion,
    )
