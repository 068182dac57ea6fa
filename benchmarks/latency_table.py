"""The paper's computation-time table (Appendix "Deployment") for the tiny and a mid-sized model.

Rows, batch 1, as in ``model_latency.py`` (whose batch builder and round-robin timer this script
reuses): ``flat`` (20 instruction tokens, no decision), ``act-20`` / ``act-200`` (decision + action
chunk with 20 / 200 prefix text tokens), ``reason-20/100/200`` (200 prefix tokens, decision, then
20/100/200 reasoning tokens decoded). All rows use the prefix KV cache (the deployed path); for the
tiny model the uncached rows are timed too (``model_latency.py`` prints the same cache comparison).

Sizes:

* ``tiny``: the CPU default (object tokens, width-128 4-layer backbone, ~1.5 M parameters).
* ``mid``: pixels through a SigLIP-style tower (width 384, depth 6, 16 px patches at 128 px: 64 tokens
  per camera, two cameras plus the two reference images), a width-512 8-layer backbone (MLP 2048,
  8 heads, 1 KV head) and a width-256 expert, chunk 16 (~50 M parameters).

The fitted :class:`onetwovla.policy.latency.LatencyModel` of each size is written next to the
table (``latency_model_<size>.json``) so the evaluator can use measured latencies.

    .venv/bin/python benchmarks/latency_table.py [--sizes tiny mid] [--repeats 9] [--threads 1]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_common import Report, fmt_ms, fmt_ratio, header_lines, quartiles  # noqa: E402
from model_latency import _batch, _time_interleaved  # noqa: E402

from onetwovla.data import keys  # noqa: E402
from onetwovla.modules import GemmaConfig, OneTwoVLA, OneTwoVLAConfig, VisionConfig  # noqa: E402

PAPER_S = {
    "flat": 0.082,
    "act-20": 0.102,
    "act-200": 0.104,
    "reason-20": 0.853,
    "reason-100": 2.346,
    "reason-200": 4.361,
}
"""The paper's measurements (RTX 4090, pi0-sized model, two images), seconds; act-200 is
reported as 1.27x flat in the text."""


def size_config(name: str) -> OneTwoVLAConfig:
    if name == "tiny":
        return OneTwoVLAConfig.tiny(max_prefix_len=256)
    if name == "mid":
        return OneTwoVLAConfig.tiny(
            backbone=GemmaConfig(width=512, depth=8, mlp_dim=2048, num_heads=8, num_kv_heads=1, head_dim=64),
            expert=GemmaConfig(width=256, depth=8, mlp_dim=1024, num_heads=8, num_kv_heads=1, head_dim=64),
            obs_mode="pixels",
            vision=VisionConfig(kind="siglip", patch_size=16, width=384, depth=6, mlp_dim=1536, num_heads=6),
            image_size=128,
            action_horizon=16,
            max_prefix_len=256,
        )
    raise ValueError(f"unknown size {name!r}: choose tiny or mid")


ROWS = (  # name, prefix text tokens, decoded tokens (0: act)
    ("flat", 20, 0),
    ("act-20", 20, 0),
    ("act-200", 200, 0),
    ("reason-20", 200, 20),
    ("reason-100", 200, 100),
    ("reason-200", 200, 200),
)


def row_fn(model: OneTwoVLA, td, name: str, n_out: int, use_cache: bool):
    def run():
        with torch.no_grad():
            cache = model.encode_prefix(td)
            if name != "flat":
                model.decision_logits(cache).argmax(-1)
            if n_out:
                out = model.generate_reasoning(cache, n_out, stop_at_eos=False, use_cache=use_cache)
                assert out.tokens.shape[1] == n_out
            else:
                model.sample_actions(cache, td[keys.STATE], use_cache=use_cache)

    return run


def measure(size: str, repeats: int, uncached: bool) -> dict[tuple[str, bool], list[float]]:
    torch.manual_seed(0)
    cfg = size_config(size)
    model = OneTwoVLA(cfg).eval()
    batches = {n: _batch(cfg, n) for n in (20, 200)}
    caches = (True, False) if uncached else (True,)
    times: dict[tuple[str, bool], list[float]] = {}
    for group, reps in ((ROWS[:3], repeats), (ROWS[3:], max(3, repeats // 2))):
        fns = {
            (name, c): row_fn(model, batches[n_in], name, n_out, c)
            for name, n_in, n_out in group
            for c in caches
        }
        if ("flat", True) not in fns:  # a flat reference in every group, for paired ratios
            fns["flat", "ref"] = row_fn(model, batches[20], "flat", 0, True)
        times.update(_time_interleaved(fns, reps, warmup=1))
    return times, model


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", nargs="+", default=["tiny", "mid"], choices=["tiny", "mid"])
    p.add_argument("--repeats", type=int, default=9, help="rounds for act rows (reason rows: half, >= 3)")
    p.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    p.add_argument("--out-dir", type=Path, default=None)
    p.add_argument("--tiny", action="store_true", help="smoke mode: tiny size only, 3 rounds")
    args = p.parse_args(argv)
    if args.tiny:
        args.sizes, args.repeats = ["tiny"], 3
    torch.set_num_threads(args.threads)
    from onetwovla.policy.latency import LatencyModel

    rep = Report("latency_table", args.out_dir)
    rep.add(*header_lines("Computation time per control step (paper Appendix, Deployment)"))
    summary = []
    for size in args.sizes:
        uncached = size == "tiny"
        times, model = measure(size, args.repeats, uncached)
        cfg = model.config
        rep.add(
            "",
            f"## {size}: {model.num_parameters() / 1e6:.1f} M parameters, obs_mode={cfg.obs_mode} "
            f"({cfg.num_obs_tokens} observation tokens), backbone {cfg.backbone.width}x{cfg.backbone.depth}, "
            f"expert {cfg.expert.width}, chunk {cfg.action_horizon}x{cfg.action_dim}, "
            f"{cfg.num_flow_steps} Euler steps, batch 1",
        )
        flat_ref = {False: times["flat", True], True: times["flat", "ref"]}  # same rounds as the row

        headers = [
            "row",
            "in tok",
            "out tok",
            "cached ms median (IQR)",
            "/ flat (paired)",
            "paper s (/ flat)",
        ]
        if uncached:
            headers.insert(4, "uncached ms median (IQR)")
            headers.insert(5, "cache speed-up")
        rows = []
        for name, n_in, n_out in ROWS:
            t = times[name, True]
            row = [
                name,
                n_in,
                n_out or "-",
                fmt_ms(t),
                fmt_ratio(t, flat_ref[bool(n_out)]),
                f"{PAPER_S[name]:.3f} ({PAPER_S[name] / PAPER_S['flat']:.2f}x)",
            ]
            if uncached:
                u = times[name, False]
                row.insert(4, fmt_ms(u))
                row.insert(5, f"{quartiles(u)[1] / quartiles(t)[1]:.1f}x")
            rows.append(row)
        rep.table(headers, rows)
        med = {name: quartiles(times[name, True])[1] for name, _, _ in ROWS}
        lat = LatencyModel.fit(
            [(n_out, med[name]) for name, _, n_out in ROWS if n_out], act_s=med["act-20"], flat_s=med["flat"]
        )
        out_dir = rep.out_dir
        out_dir.mkdir(parents=True, exist_ok=True)
        lat.to_json(out_dir / f"latency_model_{size}.json")
        rep.add(
            f"Fitted latency model (`latency_model_{size}.json`): act {lat.act_s * 1e3:.1f} ms, flat "
            f"{lat.flat_s * 1e3:.1f} ms, reasoning {lat.reason_base_s * 1e3:.1f} ms + "
            f"{lat.reason_per_token_s * 1e3:.2f} ms/token."
        )
        summary.append({"size": size, "params": model.num_parameters(), "median_s": med})
        del model
    (rep.out_dir / "latency_table.json").write_text(json.dumps(summary, indent=2))
    rep.add(
        "",
        "Targets: act-20 at most 1.05x flat (paper 1.24x); cached decoding at least "
        "5x faster than recomputation at 200 tokens (tiny, see the speed-up column).",
    )
    rep.write()


if __name__ == "__main__":
    main()
