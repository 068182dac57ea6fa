"""What the training step would gain from not computing dead rows in the last backbone layer.

In a training forward (paper Sec. 3.1) the backbone's final outputs are read at [EOP] (decision
logits) and at the suffix positions (reasoning loss) only; the last layer's keys and values of the
other prefix tokens are still needed (the suffix and the action expert attend to them), but their
query, attention output, output projection and MLP are computed and thrown away. pi0 (LeRobot,
openpi) does the same. This script runs a prototype of the pruned forward (a re-implementation of
``OneTwoVLA.forward`` + ``mixture_forward`` whose last layer computes queries, output projection
and MLP for the kept rows only), checks that it gives the same three losses as the model, and
times one training step at the configuration matched to LeRobot's ``PI0Policy`` (see
``vs_lerobot_pi0.py``): the model as it is, pruned, trimmed (text cut to the real tokens, as
``TrainingSampler`` does) and both, against LeRobot.

The prototype lives here only to measure the gain; the change belongs in ``onetwovla.modules``.

    .venv/bin/python benchmarks/last_layer_pruning.py [--repeats 8] [--batch-size 32] [--threads 1]
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import sys
import warnings
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")

import torch  # noqa: E402
import torch.nn.functional as F  # noqa: E402
from tensordict import TensorDict  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_common import Report, fmt_ms, fmt_ratio, header_lines, time_rounds  # noqa: E402
from vs_lerobot_pi0 import (  # noqa: E402
    build_lerobot_pi0,
    build_tokenizer,
    count_flops,
    make_inputs,
    matched_config,
    train_step,
    trim_text,
)

from onetwovla.data import keys  # noqa: E402
from onetwovla.modules import OneTwoVLA, OneTwoVLALoss  # noqa: E402
from onetwovla.modules import model as M  # noqa: E402
from onetwovla.modules.backbone import apply_rope, rope_cos_sin  # noqa: E402


def mixture_pruned(experts, hiddens, positions, mask, keep0):
    """``mixture_forward`` for (backbone, expert) whose last layer keeps backbone rows ``keep0``
    (B, K) only; returns (backbone outputs (B, K, W), expert outputs)."""
    hs = list(hiddens)
    ref = experts[0].cfg
    B, H, KV, hd = hs[0].shape[0], ref.num_heads, ref.num_kv_heads, ref.head_dim
    tables = [rope_cos_sin(p, hd) for p in positions]
    n0, n1 = hs[0].shape[1], hs[1].shape[1]
    bidx = torch.arange(B, device=keep0.device)[:, None]
    for li in range(ref.depth):
        last = li == ref.depth - 1
        qs, ks, vs = [], [], []
        for i in range(2):
            layer = experts[i].layers[li]
            x = layer.input_layernorm(hs[i])  # (B, L, W)
            L = x.shape[1]
            cos, sin = tables[i]
            k = layer.self_attn.k_proj(x).view(B, L, KV, hd).transpose(1, 2)
            ks.append(apply_rope(k, cos, sin))
            vs.append(layer.self_attn.v_proj(x).view(B, L, KV, hd).transpose(1, 2))
            if last and i == 0:  # queries of the kept rows only
                x = x[bidx, keep0]  # (B, K, W)
                cos, sin = (t[bidx, :, keep0].transpose(1, 2) for t in (cos, sin))
                L = x.shape[1]
            q = layer.self_attn.q_proj(x).view(B, L, H, hd).transpose(1, 2)
            qs.append(apply_rope(q, cos, sin))
        q, k, v = torch.cat(qs, 2), torch.cat(ks, 2), torch.cat(vs, 2)
        k, v = k.repeat_interleave(H // KV, 1), v.repeat_interleave(H // KV, 1)
        m = mask
        if last:
            rows = torch.cat([keep0, n0 + torch.arange(n1, device=keep0.device)[None].expand(B, -1)], 1)
            m = mask[bidx, rows]
        att = F.scaled_dot_product_attention(q, k, v, attn_mask=m[:, None])
        att = att.transpose(1, 2).reshape(B, -1, H * hd)
        start = 0
        for i in range(2):
            layer = experts[i].layers[li]
            base = hs[i][bidx, keep0] if (last and i == 0) else hs[i]
            L = base.shape[1]
            h = base + layer.self_attn.o_proj(att[:, start : start + L])
            hs[i] = h + layer.mlp(layer.post_attention_layernorm(h))
            start += L
    return [experts[i].norm(hs[i]) for i in range(2)]


def forward_pruned(model: OneTwoVLA, td) -> TensorDict:
    """``OneTwoVLA.forward`` (batch with actions) through :func:`mixture_pruned`."""
    embeds, pad, last = model.embed_prefix(td)
    B, Np = pad.shape
    dev = pad.device
    s_tok, s_mask = td[keys.SUFFIX_TOKENS], td[keys.SUFFIX_MASK].bool()
    Ns = s_tok.shape[1]
    actions = model.normalize_action(td[keys.ACTION].float())
    state = model.normalize_state(td[keys.STATE].float())
    noise = torch.randn_like(actions)
    time = model.flow.sample_time(B, dev)
    t = time[:, None, None]
    expert_in = model.flow.embed(state, t * noise + (1.0 - t) * actions, time)
    Ne = expert_in.shape[1]
    n_real = pad.sum(1, keepdim=True)
    total = Np + Ns + Ne
    mask = torch.zeros(B, total, total, dtype=torch.bool, device=dev)
    mask[:, :, :Np] = pad[:, None, :]
    causal = torch.ones(Ns, Ns, dtype=torch.bool, device=dev).tril()
    mask[:, Np : Np + Ns, Np : Np + Ns] = causal[None] & s_mask[:, None, :]
    mask[:, Np + Ns :, Np + Ns :] = model.flow.block_mask(B, dev)
    mask |= torch.eye(total, dtype=torch.bool, device=dev)[None]
    prefix_pos = (pad.long().cumsum(1) - 1).clamp_min(0)
    h0 = torch.cat([embeds, model.backbone.embed(s_tok)], 1)
    p0 = torch.cat([prefix_pos, n_real + torch.arange(Ns, device=dev)[None]], 1)
    keep0 = torch.cat([last[:, None], Np + torch.arange(Ns, device=dev)[None].expand(B, -1)], 1)
    p1 = n_real + torch.arange(Ne, device=dev)[None]
    out_b, out_e = mixture_pruned([model.backbone, model.expert], [h0, expert_in], [p0, p1], mask, keep0)
    out = {
        M.OUT_FLOW_TARGET: noise - actions,
        M.OUT_FLOW_TIME: time,
        M.OUT_DECISION_LOGITS: F.linear(out_b[:, 0], model.decision_weight()),
        M.OUT_SUFFIX_HIDDEN: out_b[:, 1:],
        M.OUT_FLOW_PRED: model.flow.velocity(out_e),
    }
    return TensorDict(out, batch_size=[B])


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=8)
    p.add_argument("--batch-size", type=int, default=32)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--out-dir", type=Path, default=None)
    p.add_argument("--tiny", action="store_true", help="smoke mode: batch 4, 2 rounds")
    args = p.parse_args(argv)
    if args.tiny:
        args.repeats, args.batch_size = 2, 4
    torch.set_num_threads(args.threads)
    logging.getLogger("lerobot").setLevel(logging.ERROR)
    warnings.filterwarnings("ignore", category=FutureWarning)

    rep = Report("last_layer_pruning", args.out_dir)
    rep.add(*header_lines("Training step with the last backbone layer's dead rows pruned", ["lerobot"]))
    tok = build_tokenizer()
    cfg = matched_config(tok, vision_depth=4, horizon=8, steps=10)
    torch.manual_seed(0)
    ours = OneTwoVLA(cfg).train()
    loss = OneTwoVLALoss(ours)
    with contextlib.redirect_stdout(sys.stderr):
        theirs = build_lerobot_pi0(cfg).train()
    td, batch = make_inputs(cfg, tok, args.batch_size, 48, mixed=False, seed=0)
    mixed, _ = make_inputs(cfg, tok, args.batch_size, 48, mixed=True, seed=0)

    diffs = []
    for t in (td, mixed):
        torch.manual_seed(1)
        full = loss(t)
        torch.manual_seed(1)
        pruned = loss.loss_from_outputs(t, forward_pruned(ours, t))
        diffs.append(max(abs(float(full[k].detach()) - float(pruned[k].detach())) for k in loss.out_keys))
    rep.add(
        f"- pruned vs full forward, max |loss difference| over the three terms: {max(diffs):.2e} "
        "([BOA] batch and mixed [BOR]/[BOA] batch)"
    )
    if max(diffs) > 1e-4:
        raise RuntimeError(f"pruned forward disagrees with the model (max |dloss| {max(diffs):.2e})")

    def ours_fn(t, pruned: bool):
        def f():
            out = loss.loss_from_outputs(t, forward_pruned(ours, t)) if pruned else loss(t)
            return out["loss_decision"] + out["loss_reasoning"] + out["loss_flow"]

        return f

    tt = trim_text(td)
    fns = {
        "LeRobot PI0Policy": train_step(theirs.parameters(), lambda: theirs.forward(batch)[0]),
        "ours": train_step(ours.parameters(), ours_fn(td, False)),
        "ours, last layer pruned": train_step(ours.parameters(), ours_fn(td, True)),
        "ours, text trimmed": train_step(ours.parameters(), ours_fn(tt, False)),
        "ours, pruned + trimmed": train_step(ours.parameters(), ours_fn(tt, True)),
    }
    times = time_rounds(fns, args.repeats, warmup=1)
    ref = "LeRobot PI0Policy"
    flops = {k: count_flops(fn) for k, fn in fns.items()}
    rows = [
        [
            k,
            fmt_ms(v),
            "1 (reference)" if k == ref else fmt_ratio(v, times[ref]),
            f"{flops[k] / 1e9:.2f}",
            f"{flops[k] / flops[ref]:.2f}x",
        ]
        for k, v in times.items()
    ]
    rep.add("", f"## Training step, batch {args.batch_size} (median, IQR; ratios paired per round)")
    rep.table(["variant", "ms median (IQR)", "ours / LeRobot", "GFLOP", "FLOP ratio"], rows)
    rep.write()


if __name__ == "__main__":
    main()
