"""How latency and memory grow: cameras, input tokens, output tokens, chunk length, batch size.

Sweeps around the tiny configuration (batch 1 for control-step latency, one variable at a time):

* ``cameras``: pixels mode (the shipped FiLM CNN, 16 tokens per camera, no reference images),
  1-8 cameras. ``keys.CAMERAS`` names two cameras; more are named here for the sweep only.
* ``input tokens``: object tokens + 16..512 prefix text tokens, act mode.
* ``output tokens``: reason mode, 10..200 decoded tokens after a 20-token prefix, with the KV cache
  (deployed) and without it (every token recomputes the whole sequence).
* ``chunk length``: act mode with chunks of 4..64 actions.
* ``batch size``: one training step (forward, backward, clipping, AdamW) of the tiny model on a
  mixed ``[BOR]``/``[BOA]`` batch, and of the pixel model matched to LeRobot's ``PI0Policy`` next to
  that policy (see ``vs_lerobot_pi0.py``), batch 1..64.

Latency: median and IQR over rounds, every point of a sweep timed round-robin. Memory: peak bytes
of tensors alive during one call (allocations minus frees in time order, from ``torch.profiler``
with ``profile_memory``; parameters and optimizer state allocated before the call are excluded,
gradients and activations included). Plots and a markdown table go to ``benchmarks/results/``.

    .venv/bin/python benchmarks/scaling.py [--repeats 7] [--threads 1] [--sweeps cameras tokens ...]
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import logging
import sys
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_common import Report, header_lines, quartiles, time_rounds  # noqa: E402
from model_latency import _batch  # noqa: E402

from onetwovla.data import keys  # noqa: E402
from onetwovla.modules import OneTwoVLA, OneTwoVLAConfig, OneTwoVLALoss  # noqa: E402

SWEEPS = ("cameras", "input_tokens", "output_tokens", "chunk", "batch")


# ------------------------------------------------------------------------------- memory
def peak_tensor_bytes(fn: Callable[[], object]) -> int:
    """Peak bytes of tensors allocated during ``fn()`` and alive at once (torch.profiler)."""
    from torch.profiler import ProfilerActivity, profile

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with profile(activities=[ProfilerActivity.CPU], profile_memory=True) as prof:
            fn()
    deltas = []
    for e in prof.events():
        if e.name == "[memory]":  # frees (and allocations outside any operator)
            deltas.append((e.time_range.start, e.cpu_memory_usage))
        elif e.self_cpu_memory_usage:  # allocations inside one operator
            deltas.append((e.time_range.start, e.self_cpu_memory_usage))
    deltas.sort(key=lambda d: d[0])
    cur = peak = 0
    for _, d in deltas:
        cur += d
        peak = max(peak, cur)
    return peak


@contextlib.contextmanager
def _more_cameras(n: int) -> Iterator[None]:
    old = keys.CAMERAS
    if n > len(old):
        keys.CAMERAS = (*old, *(f"camera{i}" for i in range(len(old), n)))
    try:
        yield
    finally:
        keys.CAMERAS = old


# ------------------------------------------------------------------------------- calls
def act_call(model: OneTwoVLA, td):
    def run():
        with torch.no_grad():
            cache = model.encode_prefix(td)
            model.decision_logits(cache).argmax(-1)
            model.sample_actions(cache, td[keys.STATE])

    return run


def reason_call(model: OneTwoVLA, td, n: int, use_cache: bool):
    def run():
        with torch.no_grad():
            cache = model.encode_prefix(td)
            model.decision_logits(cache).argmax(-1)
            model.generate_reasoning(cache, n, stop_at_eos=False, use_cache=use_cache)

    return run


def ours_train_call(model: OneTwoVLA, td):
    # one joint pass: the sweep measures the model's cost per token, not the trainer's batch split
    loss_fn = OneTwoVLALoss(model, split_passes=False)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4, betas=(0.9, 0.95), weight_decay=1e-4)

    def run():
        out = loss_fn(td)
        (out["loss_decision"] + out["loss_reasoning"] + out["loss_flow"]).backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        opt.zero_grad(set_to_none=True)

    return run


# ------------------------------------------------------------------------------- sweeps
def sweep_points(name: str, quick: bool) -> tuple[str, list[tuple[str, object, Callable]]]:
    """(x label, [(series, x, call)]) for one sweep; models are built here."""
    base = OneTwoVLAConfig.tiny(max_prefix_len=512)
    pts: list[tuple[str, object, Callable]] = []
    if name == "cameras":
        for n in (1, 2) if quick else (1, 2, 4, 8):
            with _more_cameras(n):
                cfg = OneTwoVLAConfig.tiny_pixels(num_cameras=n, use_reference=False)
                td = _batch(cfg, 20)
            pts.append(("act (pixels, FiLM CNN)", n, act_call(OneTwoVLA(cfg).eval(), td)))
        return "cameras (16 image tokens each)", pts
    if name == "input_tokens":
        model = OneTwoVLA(base).eval()
        for n in (16, 64) if quick else (16, 32, 64, 128, 256, 512):
            pts.append(("act", n, act_call(model, _batch(base, n))))
        return "prefix text tokens", pts
    if name == "output_tokens":
        model = OneTwoVLA(base).eval()
        td = _batch(base, 20)
        for n in (10, 25) if quick else (10, 25, 50, 100, 200):
            pts.append(("reason, KV cache", n, reason_call(model, td, n, True)))
            if n <= 100:
                pts.append(("reason, no cache", n, reason_call(model, td, n, False)))
        return "decoded reasoning tokens", pts
    if name == "chunk":
        for h in (4, 8) if quick else (4, 8, 16, 32, 64):
            cfg = dataclasses.replace(base, action_horizon=h)
            pts.append(("act", h, act_call(OneTwoVLA(cfg).eval(), _batch(cfg, 20))))
        return "action chunk length", pts
    if name == "batch":
        from vs_lerobot_pi0 import build_lerobot_pi0, build_tokenizer, make_inputs, matched_config

        tok = build_tokenizer()
        tiny = OneTwoVLA(OneTwoVLAConfig.tiny()).train()
        mcfg = matched_config(tok, vision_depth=4, horizon=8, steps=10)
        ours_px = OneTwoVLA(mcfg).train()
        with contextlib.redirect_stdout(sys.stderr):
            theirs = build_lerobot_pi0(mcfg).train()
        for b in (1, 4) if quick else (1, 4, 16, 32, 64):
            pts.append(
                (
                    "ours tiny (objects), mixed batch",
                    b,
                    ours_train_call(tiny, tiny.config.fake_batch(b, 32, 24)),
                )
            )
            td, lb = make_inputs(mcfg, tok, b, 48, mixed=False, seed=b)
            pts.append(("ours matched pixels, [BOA] batch", b, ours_train_call(ours_px, td)))
            pts.append(("LeRobot PI0Policy matched", b, _lerobot_train_call(theirs, lb)))
        return "batch size (training step)", pts
    raise ValueError(f"unknown sweep {name!r}")


def _lerobot_train_call(policy, batch):
    opt = torch.optim.AdamW(policy.parameters(), lr=1e-4, betas=(0.9, 0.95), weight_decay=1e-4)

    def run():
        policy.forward(batch)[0].backward()
        torch.nn.utils.clip_grad_norm_(policy.parameters(), 1.0)
        opt.step()
        opt.zero_grad(set_to_none=True)

    return run


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sweeps", nargs="+", default=list(SWEEPS), choices=SWEEPS)
    p.add_argument("--repeats", type=int, default=7, help="timed rounds per sweep (batch sweep: 3)")
    p.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    p.add_argument("--out-dir", type=Path, default=None)
    p.add_argument("--tiny", action="store_true", help="smoke mode: two points per sweep, 2 rounds")
    args = p.parse_args(argv)
    if args.tiny:
        args.repeats = 2
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    logging.getLogger("lerobot").setLevel(logging.ERROR)
    warnings.filterwarnings("ignore", category=FutureWarning)

    rep = Report("scaling", args.out_dir)
    rep.add(
        *header_lines("Scaling of latency and memory (tiny configuration, batch 1 unless noted)", ["lerobot"])
    )
    results: dict[str, tuple[str, dict[str, list[tuple[object, list[float], int]]]]] = {}
    for sweep in args.sweeps:
        xlabel, pts = sweep_points(sweep, args.tiny)
        fns = {(s, x): fn for s, x, fn in pts}
        reps = max(2, args.repeats // 2) if sweep == "batch" else args.repeats
        times = time_rounds(fns, reps, warmup=1)
        series: dict[str, list[tuple[object, list[float], int]]] = {}
        for (s, x), fn in fns.items():
            series.setdefault(s, []).append((x, times[s, x], peak_tensor_bytes(fn)))
        results[sweep] = (xlabel, series)
        rows = []
        for s, vals in series.items():
            for x, ts, mem in vals:
                lo, med, hi = quartiles(ts)
                rows.append([s, x, f"{med * 1e3:.1f} ({lo * 1e3:.1f}-{hi * 1e3:.1f})", f"{mem / 2**20:.2f}"])
        rep.add("", f"## {xlabel}")
        rep.table(["series", "x", "ms median (IQR)", "peak tensor MiB"], rows)
    _plot(rep, results)
    rep.write()


def _plot(rep: Report, results: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(results)
    for what, stem, ylabel in (
        ("time", "latency", "ms (median, IQR bars)"),
        ("mem", "memory", "peak tensor MiB"),
    ):
        fig, axes = plt.subplots(1, n, figsize=(4.2 * n, 3.6), squeeze=False)
        for ax, (sweep, (xlabel, series)) in zip(axes[0], results.items(), strict=True):
            for s, vals in series.items():
                xs = [v[0] for v in vals]
                if what == "time":
                    q = [quartiles(v[1]) for v in vals]
                    med = [m * 1e3 for _, m, _ in q]
                    err = [[(m - lo) * 1e3 for lo, m, _ in q], [(hi - m) * 1e3 for _, m, hi in q]]
                    ax.errorbar(xs, med, yerr=err, marker="o", capsize=3, label=s)
                else:
                    ax.plot(xs, [v[2] / 2**20 for v in vals], marker="o", label=s)
            ax.set_xscale("log", base=2)
            ax.set_yscale("log")
            ax.set_xlabel(xlabel)
            ax.set_ylabel(ylabel)
            ax.set_title(sweep.replace("_", " "))
            ax.legend(fontsize=7)
            ax.grid(alpha=0.3, which="both")
        fig.tight_layout()
        path = rep.figure_path(stem)
        fig.savefig(path, dpi=100)
        plt.close(fig)
        rep.add(f"![{stem}]({path.name})")


if __name__ == "__main__":
    main()
