"""Run the package's CLIs as child processes, a few at a time, each with one torch thread."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path


def run_jobs(cmds: Sequence[Sequence[str]], logs: Sequence[Path], max_parallel: int, what: str) -> float:
    """Run ``cmds`` (``max_parallel`` at once), output to ``logs``; stop with the log tail on a failure.

    However this returns (done, a child failed, Ctrl-C, or SIGTERM to this process), no child is left
    running: the ones still going are terminated and waited for (a killed training resumes from its
    last checkpoint when run again). On Linux the children also get SIGTERM when this process is
    killed outright (SIGKILL). Returns the wall time in seconds."""
    t0 = time.perf_counter()
    env = {
        **os.environ,
        "OMP_NUM_THREADS": "1",
        "MKL_NUM_THREADS": "1",
        "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"),
        "HF_HUB_OFFLINE": "1",
        "TQDM_MININTERVAL": "10",
    }
    pending = list(zip(cmds, logs))
    running: list[tuple[subprocess.Popen, Sequence[str], Path]] = []
    installed, previous = _exit_on_sigterm()
    try:
        while pending or running:
            while pending and len(running) < max(1, max_parallel):
                cmd, lg = pending.pop(0)
                lg.parent.mkdir(parents=True, exist_ok=True)
                proc = subprocess.Popen(
                    list(cmd),
                    stdout=lg.open("w"),
                    stderr=subprocess.STDOUT,
                    env=env,
                    preexec_fn=_die_with(os.getpid()) if sys.platform.startswith("linux") else None,
                )
                running.append((proc, cmd, lg))
            time.sleep(0.5)
            for job in list(running):
                p, cmd, lg = job
                rc = p.poll()
                if rc is None:
                    continue
                running.remove(job)
                if rc != 0:
                    tail = "".join(lg.read_text().splitlines(keepends=True)[-30:])
                    raise SystemExit(f"{what} failed ({' '.join(cmd[2:])}), log {lg}:\n{tail}")
    finally:
        _stop([p for p, _, _ in running])
        if installed:
            signal.signal(signal.SIGTERM, previous if previous is not None else signal.SIG_DFL)
    return time.perf_counter() - t0


def _die_with(parent: int):
    """A ``preexec_fn`` for Linux children: SIGTERM when the runner dies, even by SIGKILL (which no
    handler of the runner sees), so no training is left running without its job."""

    def arm() -> None:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
        if os.getppid() != parent:  # the runner died before the request was in place
            os._exit(1)

    return arm


def _exit_on_sigterm():
    """Turn SIGTERM into ``SystemExit`` (so ``run_jobs`` stops its children). Returns (installed,
    previous handler); nothing is installed outside the main thread."""

    def handler(signum, frame):
        raise SystemExit(f"stopped by signal {signum}")

    try:
        return True, signal.signal(signal.SIGTERM, handler)
    except ValueError:
        return False, None


def _stop(procs: Sequence[subprocess.Popen], grace_s: float = 30.0) -> None:
    """Terminate ``procs`` and wait for them (killed after ``grace_s``)."""
    for p in procs:
        if p.poll() is None:
            p.terminate()
    deadline = time.monotonic() + grace_s
    for p in procs:
        try:
            p.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def collect_cmd(task: Mapping, episodes: int, workers: int, cameras: bool = True) -> list[str]:
    """``onetwovla-collect`` for a task recipe (its ``collect`` options: seed, failures, ...);
    ``cameras=False`` stores no camera frames (for object-token models)."""
    opts = [] if cameras else ["cameras=false"]
    for k, v in task["collect"].items():
        if k == "episodes":
            continue
        if isinstance(v, Mapping):  # env constructor kwargs: one override per key
            opts += [f"+{k}.{kk}={vv}" for kk, vv in v.items()]
        else:
            opts.append(f"{k}={v}")
    return [
        sys.executable,
        "-m",
        "onetwovla.cli.collect",
        f"task={task['name']}",
        f"episodes={episodes}",
        f"root={task['dataset']}",
        *opts,
        f"workers={workers}",
    ]


def store_cameras(option, model_size: str, name: str = "cameras") -> bool:
    """Whether a job's collection stores camera frames: ``option`` true, false, or ``auto`` (only
    when the model, ``model_size``, reads pixels); ``name`` is the option's name in errors."""
    if isinstance(option, bool):
        return option
    if str(option) != "auto":
        raise ValueError(f"{name} must be true, false or auto, got {option!r}")
    from onetwovla.train.recipe import reads_pixels

    return reads_pixels(model_size)


def method_overrides(task_id: str, method: str, root: Path, *options: str) -> list[str]:
    """The recipe overrides of a package CLI for one (task, method) under ``root``, one torch thread."""
    return [f"task={task_id}", f"method={method}", f"root={root}", "threads=1", *options]


def _method_cmd(module: str, task_id: str, method: str, root: Path, *options: str) -> list[str]:
    """A package CLI for one (task, method) under ``root``, with one torch thread."""
    return [sys.executable, "-m", module, *method_overrides(task_id, method, root, *options)]


def train_sizing(train_minutes: float | None, train_steps: int | None) -> tuple[float | None, list[str], str]:
    """How long each training run of a job is: ``(budget_s, overrides, label)``.

    ``train_steps`` (when set) is a fixed step count: the same models on any machine, whatever
    its speed; otherwise each run is sized to ``train_minutes`` of wall time."""
    if train_steps is not None:
        if int(train_steps) < 1:
            raise ValueError(f"train_steps must be a positive step count, got {train_steps!r}")
        return None, [f"train.steps={int(train_steps)}"], f"{int(train_steps)} steps"
    if train_minutes is None or float(train_minutes) <= 0:
        raise ValueError(f"set train_steps, or train_minutes to a positive number (got {train_minutes!r})")
    return float(train_minutes) * 60, [], f"{train_minutes} min"


def job_train_budget(
    train_minutes: float,
    job_minutes: float | None,
    elapsed_s: float,
    eval_reserve_s: float,
    overhead_s: float = 45.0,
    floor_s: float = 60.0,
) -> tuple[float, bool]:
    """The wall-time budget of each training run when the whole job has to end within
    ``job_minutes``: ``(budget_s, floored)``.

    What is left of the job after ``elapsed_s`` (collection included) goes to training, less the
    evaluation's reserve ``eval_reserve_s`` (:func:`eval_reserve_s`) and ``overhead_s`` for the
    trainers' start-up, their last steps past the budget and the report
    (about 25 s in a Hotpot main job on object rows without camera frames; the evaluation probe
    is part of ``elapsed_s``). The budget never exceeds
    ``train_minutes`` (a fast machine trains as long as without the bound) and never falls below
    ``floor_s`` (or the cap, if smaller); ``floored`` says the bound could not be kept.
    ``job_minutes=None``: ``train_minutes`` as given."""
    cap = float(train_minutes) * 60
    if job_minutes is None:
        return cap, False
    if float(job_minutes) <= 0 or eval_reserve_s < 0 or overhead_s < 0:
        raise ValueError(
            f"job_minutes must be positive and eval_reserve_s, overhead_s non-negative (got "
            f"job_minutes={job_minutes!r}, eval_reserve_s={eval_reserve_s!r}, overhead_s={overhead_s!r})"
        )
    left = float(job_minutes) * 60 - elapsed_s - eval_reserve_s - overhead_s
    floor = min(cap, floor_s)
    return max(floor, min(cap, left)), left < floor


def compose_recipe(overrides: Sequence[str]) -> dict:
    """The training / evaluation recipe ``config.yaml`` with ``overrides``, resolved (inside a
    running Hydra app, from that app's recipes folder)."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from omegaconf import OmegaConf

    if GlobalHydra.instance().is_initialized():
        cfg = compose(config_name="config", overrides=list(overrides))
    else:
        with initialize_config_dir(config_dir=str(Path(__file__).parents[1] / "recipes"), version_base=None):
            cfg = compose(config_name="config", overrides=list(overrides))
    return OmegaConf.to_container(cfg, resolve=True)


def eval_reserve_s(ratio: float, step_s: float, episodes: int, max_steps: int, rounds: int = 1) -> float:
    """The evaluation's reserve: ``episodes`` episodes of at most ``max_steps`` steps each (every
    one failing to its limit, the slow case), ``rounds`` evaluations one after another, each env
    step costing ``ratio`` times ``step_s``, the flat baseline's evaluation step measured here
    (:func:`onetwovla.eval.probe.eval_step_seconds`)."""
    if ratio < 0 or step_s < 0:
        raise ValueError(f"ratio ({ratio!r}) and step_s ({step_s!r}) must be non-negative")
    return float(ratio) * float(step_s) * int(episodes) * int(max_steps) * int(rounds)


def train_cmd(
    task_id: str,
    method: str,
    root: Path,
    model_size: str,
    budget_s: float | None,
    overrides: Sequence[str] = (),
) -> list[str]:
    """``onetwovla-train`` sized to ``budget_s`` of wall time (stopped at 1.1x), or, with
    ``budget_s=None``, run for the ``train.steps`` of the recipe and ``overrides`` (the same model
    on any machine)."""
    budget = []
    if budget_s is not None:
        budget = [f"train.time_budget_s={budget_s}", f"train.time_limit_s={budget_s * 1.1}"]
    return _method_cmd(
        "onetwovla.cli.train", task_id, method, root, f"model.size={model_size}", *budget, *overrides
    )


def eval_overrides(
    task_id: str, method: str, root: Path, episodes: int, videos: int, overrides: Sequence[str] = ()
) -> list[str]:
    """The recipe overrides of ``eval_cmd``."""
    return method_overrides(
        task_id, method, root, f"eval.episodes={episodes}", f"eval.videos={videos}", *overrides
    )


def eval_cmd(
    task_id: str, method: str, root: Path, episodes: int, videos: int, overrides: Sequence[str] = ()
) -> list[str]:
    """``onetwovla-eval`` on ``episodes`` held-out episodes."""
    return [
        sys.executable,
        "-m",
        "onetwovla.cli.evaluate",
        *eval_overrides(task_id, method, root, episodes, videos, overrides),
    ]
