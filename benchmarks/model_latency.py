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


def _cpu_name() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument(
        "--repeats", type=int, default=15, help="timed repeats per row (reason rows: a third)"
    )
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    parser.add_argument("--obs-mode", default="objects", choices=["objects", "pixels", "both"])
    parser.add_argument("--flow-steps", type=int, default=10)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)

    cfg = OneTwoVLAConfig.tiny(obs_mode=args.obs_mode, max_prefix_len=256, num_flow_steps=args.flow_steps)
    model = OneTwoVLA(cfg).eval()
    print("# OneTwoVLA step latency (paper Appendix, computation-time table)")
    print(f"command : {' '.join([os.path.basename(sys.executable), *sys.argv])}")
    print(
        f"machine : {_cpu_name()}, {os.cpu_count()} logical CPUs, load avg {os.getloadavg()[0]:.2f} "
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
