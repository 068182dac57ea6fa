"""Shared utilities of the comparison and scaling benchmarks: machine/version header, spread
statistics, paired ratios and a small report writer (markdown + PNG under ``benchmarks/results/``).

Timings of compared variants are always taken round-robin in one process (``time_rounds``), so
that load from other processes on shared CPUs falls on every variant alike; ratios are computed
per round (paired) and summarised by their median and inter-quartile range.
"""

from __future__ import annotations

import datetime as _dt
import os
import platform
import resource
import shlex
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from importlib import metadata
from pathlib import Path

import torch

RESULTS_DIR = Path(__file__).resolve().parent / "results"


# ---------------------------------------------------------------------------------------- header
def cpu_name() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def package_version(name: str) -> str:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return "not installed"


def command_line() -> str:
    exe = os.path.relpath(sys.executable) if sys.executable.startswith(os.getcwd()) else sys.executable
    return " ".join([exe, *map(shlex.quote, sys.argv)])


def header_lines(title: str, extra_packages: Sequence[str] = ()) -> list[str]:
    """Title, date, exact command, machine (CPU, cores, load, torch threads) and versions."""
    pkgs = ["onetwovla", "torch", *extra_packages]
    versions = ", ".join(f"{p} {package_version(p)}" for p in pkgs)
    return [
        f"# {title}",
        "",
        f"- date: {_dt.datetime.now(_dt.UTC).strftime('%Y-%m-%d %H:%M UTC')}",
        f"- command: `{command_line()}`",
        f"- machine: {cpu_name()}, {os.cpu_count()} logical CPUs, load average {os.getloadavg()[0]:.2f} "
        f"(1 min) at start, torch intra-op threads {torch.get_num_threads()}",
        f"- versions: python {platform.python_version()}, {versions}",
    ]


# ---------------------------------------------------------------------------------------- timing
def time_rounds(
    fns: dict[str, Callable[[], object]], repeats: int, warmup: int = 1
) -> dict[str, list[float]]:
    """Seconds per call of every function, ``repeats`` rounds of one call each, round-robin.

    Entry ``i`` of every list comes from round ``i``, so ``a[i] / b[i]`` is a paired ratio.
    """
    for _ in range(warmup):
        for fn in fns.values():
            fn()
    out: dict[str, list[float]] = {k: [] for k in fns}
    for r in range(repeats):
        order = list(fns) if r % 2 == 0 else list(reversed(fns))  # no variant always runs first
        for k in order:
            t0 = time.perf_counter()
            fns[k]()
            out[k].append(time.perf_counter() - t0)
    return out


def quartiles(values: Sequence[float]) -> tuple[float, float, float]:
    """(q25, median, q75); for fewer than 4 values the min and max stand in for the quartiles."""
    v = sorted(values)
    if len(v) < 4:
        return v[0], statistics.median(v), v[-1]
    q = statistics.quantiles(v, n=4, method="inclusive")
    return q[0], q[1], q[2]


def fmt_ms(values: Sequence[float]) -> str:
    """``median (q25-q75)`` in milliseconds."""
    lo, med, hi = quartiles(values)
    return f"{med * 1e3:.1f} ({lo * 1e3:.1f}-{hi * 1e3:.1f})"


def paired_ratio(a: Sequence[float], b: Sequence[float]) -> tuple[float, float, float]:
    """Quartiles of the per-round ratios ``a[i] / b[i]``."""
    return quartiles([x / y for x, y in zip(a, b, strict=True)])


def fmt_ratio(a: Sequence[float], b: Sequence[float]) -> str:
    lo, med, hi = paired_ratio(a, b)
    return f"{med:.2f}x (IQR {lo:.2f}-{hi:.2f})"


def peak_rss_mib() -> float:
    """Peak resident set size of this process so far (MiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


# ---------------------------------------------------------------------------------------- report
def md_table(headers: Sequence[str], rows: Sequence[Sequence[object]]) -> list[str]:
    out = ["| " + " | ".join(map(str, headers)) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    out += ["| " + " | ".join(map(str, r)) + " |" for r in rows]
    return out


class Report:
    """Lines printed as they come and written to ``benchmarks/results/<name>.md`` at the end."""

    def __init__(self, name: str, out_dir: Path | None = None) -> None:
        self.name = name
        self.out_dir = Path(out_dir) if out_dir is not None else RESULTS_DIR
        self.lines: list[str] = []

    def add(self, *lines: str) -> None:
        for line in lines:
            print(line, flush=True)
            self.lines.append(line)

    def table(self, headers: Sequence[str], rows: Sequence[Sequence[object]]) -> None:
        self.add("", *md_table(headers, rows), "")

    def figure_path(self, stem: str) -> Path:
        self.out_dir.mkdir(parents=True, exist_ok=True)
        return self.out_dir / f"{self.name}_{stem}.png"

    def write(self) -> Path:
        self.out_dir.mkdir(parents=True, exist_ok=True)
        path = self.out_dir / f"{self.name}.md"
        path.write_text("\n".join(self.lines) + "\n")
        print(f"\nwrote {path}", flush=True)
        return path


def add_episode_args(p) -> None:
    """The options every policy-episode benchmark shares: ``--env key=value`` (repeatable),
    ``--seed-base`` (the first held-out seed), ``--seed`` (the torch seed of the flow noise, per
    run), ``--threads`` and ``--out-dir``."""
    p.add_argument("--env", action="append", default=[], help="env constructor argument key=value")
    p.add_argument("--seed-base", type=int, default=1_000_000)
    p.add_argument("--seed", type=int, default=0, help="torch seed of the flow noise, per run")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--out-dir", type=Path, default=RESULTS_DIR)


def key_values(items: Sequence[str], option: str = "--env") -> dict:
    """Keyword arguments from repeated ``key=value`` options (``--env``: env constructor arguments,
    ``--policy``: ``PolicyConfig`` options; ints and floats cast, ``[...]`` read as a JSON list,
    ``null`` as None)."""
    out: dict = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise ValueError(f"{option} {item!r}: expected key=value")
        if text in ("null", "None"):
            out[key] = None
            continue
        value: object = text
        if text.startswith("["):  # a list: key=[-0.15,0.08]
            import json

            try:
                out[key] = json.loads(text)
                continue
            except ValueError as e:
                raise ValueError(f"{option} {item!r}: not a JSON list ({e})") from e
        for cast in (int, float):
            try:
                value = cast(text)
                break
            except ValueError:
                pass
        out[key] = value
    return out


# ------------------------------------------------------------------------- trained-policy episodes
def _method_block(method: str, block: str) -> dict:
    """One block of the method recipe as the recipes compose it (its Hydra defaults applied, so
    ``onetwovla_vl`` gets the blocks it inherits from ``onetwovla``)."""
    import onetwovla
    from onetwovla.cli._jobs import compose_recipe

    path = Path(onetwovla.__file__).parent / "recipes" / "method" / f"{method}.yaml"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no method recipe {method!r}")
    return dict(compose_recipe([f"method={method}"])["method"].get(block) or {})


def method_backend(method: str) -> dict:
    """The ``backend`` options of the shipped method recipe ``recipes/method/<method>.yaml``."""
    return _method_block(method, "backend")


def method_policy(method: str) -> dict:
    """The ``policy`` options (``PolicyConfig``) of the shipped method recipe."""
    return _method_block(method, "policy")


def load_policy(
    run: str,
    method: str,
    task: str,
    reasoner: str | None = None,
    backend: dict | None = None,
    policy: dict | None = None,
):
    """The evaluator's policy and state layout for a trained run or checkpoint folder
    (``reasoner``: System Two's run for ``method="dual_system"``; ``backend``: ``ModelBackend``
    options, by default the method recipe's ``backend``, e.g. its ``noise_scale``; ``policy``:
    ``PolicyConfig`` options, by default the method recipe's ``policy``, e.g. its ``gripper_split``)."""
    from onetwovla.eval.recipe import build_policy

    if backend is None:
        backend = method_backend(method)
    if policy is None:
        policy = method_policy(method)
    cfg = {
        "method": {"name": method, "policy": policy, "reasoner_run": reasoner, "backend": backend or {}},
        "task": {"name": task, "required_fields": None},
        "run_dir": run,
    }
    policy, layout, _ = build_policy(cfg)
    return policy, layout


def policy_episodes(
    policy,
    layout,
    task: str,
    seeds: Sequence[int],
    wrap: Callable,
    seed_torch: bool = False,
    env_kwargs: dict | None = None,
):
    """Roll ``policy`` out for one episode per seed (one env built with ``env_kwargs``,
    ``wrap(gym_env)`` around it; with ``seed_torch`` the torch RNG is seeded with the episode seed)
    and yield the wrapper after each."""
    import onetwovla.envs
    from onetwovla.policy.env import make_env

    holder: list = []

    def keep(env):
        holder[:] = [wrap(env)]
        return holder[0]

    for seed in seeds:
        if seed_torch:
            torch.manual_seed(seed)
        env = make_env(
            onetwovla.envs.env_id(task), layout, seeds=[seed], env_kwargs=env_kwargs, gym_wrappers=[keep]
        )
        try:
            env.rollout(holder[0].unwrapped.default_max_steps, policy, break_when_any_done=True)
            yield holder[0]
        finally:
            env.close()


def labelled_runs(p, items: Sequence[str], form: str = "label=RUN") -> list[tuple[str, str]]:
    """``[(label, run), ...]`` from ``label=RUN`` arguments; a bad one is the parser ``p``'s error."""
    out = []
    for item in items:
        label, sep, run = item.partition("=")
        if not sep:
            p.error(f"{item!r}: expected {form}")
        out.append((label, run))
    return out


def add_run_dataset_args(p) -> None:
    """The arguments of a script that reads trained OneTwoVLA runs on a dataset's frames
    (:func:`run_on_dataset`): ``label=RUN ...``, ``--dataset``, ``--task``, ``--override``, ``--split``."""
    p.add_argument("runs", nargs="+", help="label=RUN (a trained run or checkpoint folder)")
    p.add_argument("--dataset", required=True)
    p.add_argument("--task", default="hotpot_regrasp", help="recipe task file the runs were trained with")
    p.add_argument(
        "--override", action="append", default=[], help="recipe override the runs were trained with"
    )
    p.add_argument("--split", choices=("val", "train"), default="val")


def run_on_dataset(run: str, dataset: str, task: str, overrides: Sequence[str] = (), split: str = "val"):
    """A trained run and the training samples of a dataset's episodes, as it was trained:
    ``(model, source, sampler)``. The recipe is composed with ``task``, the run's method (its
    ``recipe.json``, in the run folder or above a checkpoint folder; ``onetwovla`` without one)
    and ``overrides`` (the task file's supervision rules, any ``sample.*`` the run was trained
    with), and the samples carry that method's prefix (flat's is the instruction alone); the validation
    split follows the run's training seed (its ``train_config.json``); ``split`` is ``"val"``
    (the held-out episodes) or ``"train"``."""
    import json

    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from onetwovla.data.samples import FrameSource, TrainingSampler
    from onetwovla.data.tokenizer import OneTwoTokenizer
    from onetwovla.modules import OneTwoVLA
    from onetwovla.train.checkpoint import deployable_model_dir
    from onetwovla.train.recipe import _sample_config, split_source

    method = "onetwovla"
    for folder in (Path(run), *list(Path(run).parents)[:2]):
        if (folder / "recipe.json").is_file():
            method = json.loads((folder / "recipe.json").read_text())["method"]["name"]
            break
    recipes = Path(__file__).resolve().parents[1] / "recipes"
    with initialize_config_dir(config_dir=str(recipes), version_base=None):
        cfg = OmegaConf.to_container(
            compose("config", overrides=[f"task={task}", f"method={method}", *overrides]), resolve=True
        )
    model_dir = deployable_model_dir(run)
    model = OneTwoVLA.from_pretrained(model_dir).eval()
    tok = OneTwoTokenizer.load(model_dir / "tokenizer")
    seed = int(cfg.get("train", {}).get("seed", 0))
    train_cfg = Path(run) / "train_config.json"
    if train_cfg.is_file():
        seed = int(json.loads(train_cfg.read_text()).get("seed", seed))
    val_fraction = float(cfg.get("val_fraction", 0.1))
    train_src, val_src = split_source(FrameSource.from_dataset(dataset), val_fraction, seed)
    src = val_src if split == "val" and val_src is not None else train_src
    prefix_mode = cfg["method"].get("prefix_mode", "reasoning")
    return model, src, TrainingSampler([src], tok, _sample_config(cfg, prefix_mode, seed))
