"""Latency of one control step, as in the paper's Appendix "Deployment" table (Table: computation times).

Rows (batch size 1, the tiny configuration unless told otherwise):

* ``flat``       - pi0-style flat VLA: 20 instruction tokens, no decision token, an action chunk.
* ``act-20``     - OneTwoVLA acting: 20 prefix tokens, the [BOA]/[BOR] decision, an action chunk.
* ``act-200``    - the same with 200 prefix tokens (instruction + reasoning in force).
* ``reason-N``   - 200 prefix tokens, the decision, then N reasoning tokens decoded (N = 20/100/200).

Each row runs with the prefix KV cache (the deployed path) and without it (every denoising step /
every decoded token recomputes the transformer over the whole sequence). Targets: act-20 at most
1.05x flat; cached decoding at least 5x faster than recomputation at 200 tokens.

    .venv/bin/python benchmarks/model_latency.py [--repeats 15] [--threads 1] [--obs-mode objects]

``--inference-ab`` instead times the inference calls (``encode_prefix``, ``sample_actions``, 20 decoded
reasoning tokens) at batch 4 and 1 on the fused inference path (``GemmaModel.fused``, additive
attention bias, rotary tables once per call) against the module path they replaced (the same
``mixture_forward`` on the ``nn.Module`` experts with a boolean mask, as training runs it),
round-robin in one process, and writes ``benchmarks/results/inference_fast.md``.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time

import torch
from tensordict import TensorDict

from onetwovla.data import keys
from onetwovla.modules import OneTwoVLA, OneTwoVLAConfig
from onetwovla.modules.reference import reference_encode_prefix, reference_reasoning, reference_sample_actions

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_common import cpu_name  # noqa: E402


def _batch(cfg: OneTwoVLAConfig, n_text: int) -> TensorDict:
    td = cfg.fake_batch(1, prefix_len=max(n_text, 3), suffix_len=3, seed=0)
    tokens = torch.randint(10, cfg.vocab_size, (1, n_text))
    tokens[0, 0], tokens[0, -1] = cfg.bos_id, cfg.eop_id
    td[keys.PREFIX_TOKENS] = tokens
    td[keys.PREFIX_MASK] = torch.ones(1, n_text, dtype=torch.bool)
    return td


def _time_interleaved(fns: dict, repeats: int, warmup: int = 2) -> dict[object, list[float]]:
    """Time every function ``repeats`` times, round-robin, so that load from other processes on
    the shared CPUs falls on all rows alike."""
    for _ in range(warmup):
        for fn in fns.values():
            fn()
    out: dict[object, list[float]] = {k: [] for k in fns}
    for _ in range(repeats):
        for k, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            out[k].append(time.perf_counter() - t0)
    return out


def _ab_rows(model: OneTwoVLA, batch_size: int, repeats: int, n_reason: int = 20) -> list[tuple]:
    """Table rows of the three inference calls at one batch size, after vs before."""
    from bench_common import fmt_ms, fmt_ratio, time_rounds

    cfg = model.config
    td = cfg.fake_batch(batch_size, prefix_len=12, suffix_len=3, seed=0)
    state = td[keys.STATE]
    noise = torch.randn(batch_size, cfg.action_horizon, cfg.action_dim)
    cache, ref_cache = model.encode_prefix(td), reference_encode_prefix(model, td)
    calls = {
        "encode_prefix": (lambda: model.encode_prefix(td).k, lambda: reference_encode_prefix(model, td).k),
        "sample_actions": (
            lambda: model.sample_actions(cache, state, noise=noise),
            lambda: reference_sample_actions(model, ref_cache, state, noise),
        ),
        f"reasoning ({n_reason} tokens)": (
            lambda: model.generate_reasoning(cache, n_reason, stop_at_eos=False).tokens,
            lambda: reference_reasoning(model, ref_cache, n_reason),
        ),
    }
    rows = []
    for name, (after, before) in calls.items():  # round-robin per call
        t = time_rounds({"after": after, "before": before}, repeats, warmup=2)
        diff = (after().float() - before().float()).abs().max().item()
        rows.append(
            (
                name,
                batch_size,
                fmt_ms(t["before"]),
                fmt_ms(t["after"]),
                fmt_ratio(t["before"], t["after"]),
                f"{diff:.1e}",
            )
        )
    return rows


@torch.no_grad()
def inference_ab(args: argparse.Namespace) -> None:
    from bench_common import Report, header_lines

    cfg = OneTwoVLAConfig.tiny(num_flow_steps=args.flow_steps)
    model = OneTwoVLA(cfg).eval()
    for p in model.parameters():  # a non-trivial model: norm weights away from zero too
        p.add_(0.05 * torch.randn_like(p))
    report = Report("inference_fast")
    report.add(*header_lines("OneTwoVLA inference: fused path vs module path"))
    report.add(
        f"- model: tiny, {model.num_parameters() / 1e6:.2f} M params; expert width {cfg.expert.width}, depth "
        f"{cfg.expert.depth}, {cfg.expert.num_heads} heads / {cfg.expert.num_kv_heads} KV head; "
        f"{cfg.num_flow_steps} Euler steps over {1 + cfg.action_horizon} action-expert tokens; "
        f"prefix {cfg.num_obs_tokens} observation + 12 text tokens",
        f"- {args.repeats} rounds round-robin (alternating order); median (q25-q75) ms; speed-up = paired "
        "per-round ratio before / after, median (IQR); max abs diff = largest output difference "
        "(keys of layer-stacked prefix cache, actions, token ids)",
    )
    rows = [row for batch_size in (4, 1) for row in _ab_rows(model, batch_size, args.repeats)]
    report.table(["call", "batch", "before ms", "after ms", "speed-up", "max abs diff"], rows)
    report.add(f"- load average {os.getloadavg()[0]:.2f} (1 min) at end; the CPUs are shared")
    report.write()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument(
        "--repeats", type=int, default=15, help="timed repeats per row (reason rows: a third)"
    )
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    parser.add_argument("--obs-mode", default="objects", choices=["objects", "pixels", "both"])
    parser.add_argument("--flow-steps", type=int, default=10)
    parser.add_argument(
        "--inference-ab", action="store_true", help="fused vs module inference path (see the docstring)"
    )
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    if args.inference_ab:
        inference_ab(args)
        return

    cfg = OneTwoVLAConfig.tiny(obs_mode=args.obs_mode, max_prefix_len=256, num_flow_steps=args.flow_steps)
    model = OneTwoVLA(cfg).eval()
    print("# OneTwoVLA step latency (paper Appendix, computation-time table)")
    print(f"command : {' '.join([os.path.basename(sys.executable), *sys.argv])}")
    print(
        f"machine : {cpu_name()}, {os.cpu_count()} logical CPUs, load avg {os.getloadavg()[0]:.2f} "
        f"(1 min) at start, torch threads {torch.get_num_threads()}"
    )
    print(f"versions: python {platform.python_version()}, torch {torch.__version__}")
    print(
        f"model   : tiny, {model.num_parameters() / 1e6:.2f} M params, obs_mode={cfg.obs_mode} "
        f"({cfg.num_obs_tokens} observation tokens), action chunk {cfg.action_horizon}x{cfg.action_dim}, "
        f"{cfg.num_flow_steps} Euler steps, batch 1"
    )

    def act(td, use_cache: bool, decide: bool):
        def run():
            with torch.no_grad():
                cache = model.encode_prefix(td)
                if decide:
                    model.decision_logits(cache).argmax(-1)
                model.sample_actions(cache, td[keys.STATE], use_cache=use_cache)

        return run

    def reason(td, n: int, use_cache: bool):
        def run():
            with torch.no_grad():
                cache = model.encode_prefix(td)
                model.decision_logits(cache).argmax(-1)
                out = model.generate_reasoning(cache, n, stop_at_eos=False, use_cache=use_cache)
                assert out.tokens.shape[1] == n

        return run

    td20, td200 = _batch(cfg, 20), _batch(cfg, 200)
    rows = [
        ("flat", 20, 0, lambda c: act(td20, c, decide=False), args.repeats),
        ("act-20", 20, 1, lambda c: act(td20, c, decide=True), args.repeats),
        ("act-200", 200, 1, lambda c: act(td200, c, decide=True), args.repeats),
        ("reason-20", 200, 20, lambda c: reason(td200, 20, c), max(3, args.repeats // 3)),
        ("reason-100", 200, 100, lambda c: reason(td200, 100, c), max(3, args.repeats // 3)),
        ("reason-200", 200, 200, lambda c: reason(td200, 200, c), max(3, args.repeats // 3)),
    ]
    groups = [rows[:3], rows[3:]]  # act rows, reason rows: each group timed round-robin
    times: dict[tuple[str, bool], list[float]] = {}
    for group in groups:
        fns = {(name, c): make(c) for name, _, _, make, _ in group for c in (True, False)}
        times.update(_time_interleaved(fns, group[0][4]))
    results: dict[tuple[str, bool], float] = {}
    fast: dict[tuple[str, bool], float] = {}
    print()
    print(
        f"{'row':<11} {'in tok':>6} {'out tok':>7} | {'cached ms (p10-p90)':>24} | "
        f"{'no cache ms (p10-p90)':>24} | speed-up"
    )
    print("-" * 96)
    for name, n_in, n_out, _, _ in rows:
        cells = []
        for use_cache in (True, False):
            ts = sorted(times[name, use_cache])
            med = statistics.median(ts)
            lo, hi = ts[int(0.1 * (len(ts) - 1))], ts[int(round(0.9 * (len(ts) - 1)))]
            results[name, use_cache], fast[name, use_cache] = med, lo
            cells.append(f"{med * 1e3:9.1f} ({lo * 1e3:6.1f}-{hi * 1e3:6.1f})")
        speed = results[name, False] / results[name, True]
        print(
            f"{name:<11} {n_in:>6} {n_out if n_out else '-':>7} | {cells[0]:>24} | {cells[1]:>24} | "
            f"{speed:6.1f}x"
        )
    flat = results["flat", True]
    print()
    print(
        f"act-20 / flat  (cached): {results['act-20', True] / flat:.3f}x median, "
        f"{fast['act-20', True] / fast['flat', True]:.3f}x p10   (target <= 1.05; paper 1.24)"
    )
    print(f"act-200 / flat (cached): {results['act-200', True] / flat:.3f}x   (paper 1.27)")
    print(
        f"reason-200 no-cache / cached: {results['reason-200', False] / results['reason-200', True]:.1f}x "
        "(target >= 5)"
    )
    print(
        f"load avg {os.getloadavg()[0]:.2f} (1 min) at end: the CPUs are shared, so spreads include "
        "other processes' work"
    )


if __name__ == "__main__":
    main()
