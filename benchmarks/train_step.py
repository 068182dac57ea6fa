"""Time of one training step of the tiny model: the trainer's optimizer and EMA update against
their per-tensor forms (``torch.optim.AdamW`` default loop, one ``lerp_`` per parameter), and the
trainer's loss in two passes (samples that supervise reasoning text, and the others with their
suffix cut to the decision token) against one joint pass over the batch padded to its longest text.

A step is what ``onetwovla.train.Trainer`` does per batch: loss forward, backward, gradient
clipping, AdamW step, EMA update. The batches come from Hotpot expert episodes (collected into a
temporary folder unless ``--dataset`` names a collected one) with the training recipe's tokenizer,
so sequence lengths are the main job's. All variants train identical copies of the model on the
same batches, round-robin, so the ratio is paired per round.

    MUJOCO_GL=egl python benchmarks/train_step.py [--method onetwovla|flat] [--batch-size 16] [--dataset DIR]
        [--without-reference] [--flow-draws 2 4] [--full-slots]

``--flow-draws K ...`` also times the trainer's step with K flow-matching draws per sample (K
action-expert blocks beside one prefix pass, ``method.loss.flow_draws``). ``--full-slots`` also
times it with every object slot in the prefix (``OneTwoVLAConfig.drop_empty_slots=False``).
"""

from __future__ import annotations

import argparse
import copy
import os
import tempfile
from pathlib import Path

import torch
from bench_common import fmt_ms, fmt_ratio, header_lines, md_table, time_rounds

from onetwovla.data import keys
from onetwovla.data.samples import FrameSource, SampleConfig, TrainingSampler
from onetwovla.data.supervision import SupervisionConfig
from onetwovla.modules import OneTwoVLA, OneTwoVLALoss
from onetwovla.train.ema import EMA
from onetwovla.train.recipe import build_tokenizer, corpus, model_config
from onetwovla.train.trainer import total_loss


class _PerParamEMA(EMA):
    """The EMA update one parameter at a time (the trainer's update before the multi-tensor form)."""

    @torch.no_grad()
    def update(self, module: torch.nn.Module) -> None:
        for name, p in module.named_parameters():
            if name in self.shadow:
                self.shadow[name].lerp_(p.detach(), 1.0 - self.decay)


def step_fn(model, batches, fused: bool, split: bool, flow_draws: int = 1):
    loss = OneTwoVLALoss(model, split_passes=split, flow_draws=flow_draws)
    params = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=1e-4, weight_decay=1e-4, **({"fused": True} if fused else {}))
    ema = EMA(model, 0.99) if fused else _PerParamEMA(model, 0.99)
    it = iter(range(10**9))

    def run():
        b = batches[next(it) % len(batches)]
        total_loss(loss(b)).backward()
        torch.nn.utils.clip_grad_norm_(params, 1.0)
        opt.step()
        opt.zero_grad(set_to_none=True)
        ema.update(model)

    return run


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--method", choices=("onetwovla", "flat"), default="onetwovla")
    p.add_argument("--batch-size", type=int, default=16, help="the main job's batch")
    p.add_argument("--repeats", type=int, default=48, help="rounds (two cycles of the batches)")
    p.add_argument("--batches", type=int, default=24, help="distinct batches, cycled")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--dataset", default=None, help="a collected dataset (default: 20 Hotpot episodes)")
    p.add_argument(
        "--without-reference",
        action="store_true",
        help="also time the trainer's step on a model without the reference frame (the baselines' layout)",
    )
    p.add_argument("--flow-draws", type=int, nargs="*", default=[], help="also time K flow draws per sample")
    p.add_argument(
        "--full-slots",
        action="store_true",
        help="also time the trainer's step with every object slot kept (drop_empty_slots=False)",
    )
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)

    tmp = None
    if args.dataset is None:
        os.environ.setdefault("MUJOCO_GL", "egl")
        from onetwovla.cli.collect import CollectConfig, collect

        tmp = tempfile.TemporaryDirectory(prefix="onetwovla-bench-")
        args.dataset = str(Path(tmp.name) / "hotpot")
        collect(CollectConfig(task="Hotpot", episodes=20, root=args.dataset, seed=0))
    robot = FrameSource.from_dataset(args.dataset)
    tok = build_tokenizer("phrase", corpus(robot.annotations), 1024)
    mode = "reasoning" if args.method == "onetwovla" else "instruction"
    # the recipes' sampling: R in the prefix without its scene description
    scfg = SampleConfig(seed=0, context_scene=False, supervision=SupervisionConfig(prefix_mode=mode))
    sampler = TrainingSampler([robot], tok, scfg)
    batches = [sampler.sample(args.batch_size) for _ in range(args.batches)]
    base = OneTwoVLA(model_config("tiny", tok, sampler, scfg))
    base.set_normalization(sampler.stats())
    fns = {
        "per-tensor AdamW, per-parameter EMA, one joint pass": step_fn(
            copy.deepcopy(base), batches, fused=False, split=False
        ),
        "fused AdamW, multi-tensor EMA, one joint pass": step_fn(
            copy.deepcopy(base), batches, fused=True, split=False
        ),
        "fused AdamW, multi-tensor EMA, reasoning and action samples in two passes (trainer)": step_fn(
            copy.deepcopy(base), batches, fused=True, split=True
        ),
    }
    no_ref = "the trainer's step without the reference frame (use_reference=False)"
    if args.without_reference:
        torch.manual_seed(0)
        bare = OneTwoVLA(model_config("tiny", tok, sampler, scfg, {"use_reference": False}))
        bare.set_normalization(sampler.stats())
        fns[no_ref] = step_fn(bare, batches, fused=True, split=True)
    full_slots = "the trainer's step with every object slot kept (drop_empty_slots=False)"
    if args.full_slots:
        keep = OneTwoVLA(model_config("tiny", tok, sampler, scfg, {"drop_empty_slots": False}))
        keep.load_state_dict(base.state_dict())
        fns[full_slots] = step_fn(keep, batches, fused=True, split=True)
    draws = {k: f"the trainer's step with {k} flow draws per sample" for k in args.flow_draws}
    for k, name in draws.items():
        fns[name] = step_fn(copy.deepcopy(base), batches, fused=True, split=True, flow_draws=k)
    times = time_rounds(fns, args.repeats, warmup=3)
    old, joint, new = list(times.values())[:3]
    n_text = sum(int(b[keys.REASONING_MASK][:, 1:].any(-1).sum()) for b in batches)
    suffix = sum(b[keys.SUFFIX_TOKENS].shape[1] for b in batches) / len(batches)
    lines = header_lines(f"training step, tiny {args.method}, batch {args.batch_size}, {args.dataset}")
    lines.append(
        f"- {len(batches)} batches: {n_text} of {len(batches) * args.batch_size} samples supervise "
        f"reasoning text; mean batch suffix length {suffix:.1f} tokens"
    )
    rows = [[k, fmt_ms(v)] for k, v in times.items()]
    rows.append(["ratio fused / per-tensor (one joint pass)", fmt_ratio(joint, old)])
    rows.append(["ratio two passes / one joint pass (fused)", fmt_ratio(new, joint)])
    # batches differ (about half hold no reasoning sample): the ratio of total times is the throughput's
    total = f"{sum(new) / sum(joint):.2f}x"
    rows.append(["ratio of total time over all rounds, two passes / one joint pass", total])
    rows.append(["ratio trainer / per-tensor, one joint pass", fmt_ratio(new, old)])
    if args.without_reference:
        ratio = fmt_ratio(times[no_ref], new)
        rows.append(["ratio without / with the reference frame (the trainer's step)", ratio])
    if args.full_slots:
        ratio = fmt_ratio(new, times[full_slots])
        rows.append(["ratio empty object slots dropped (the default) / every slot kept", ratio])
    for k, name in draws.items():
        rows.append([f"ratio {k} flow draws / 1 (the trainer's step)", fmt_ratio(times[name], new)])
    lines += ["", *md_table(["variant", "ms per step, median (IQR)"], rows)]
    print("\n".join(lines))
    if tmp is not None:
        tmp.cleanup()


if __name__ == "__main__":
    main()
