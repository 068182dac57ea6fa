"""OneTwoVLA against LeRobot's ``PI0Policy`` at a matched configuration, measured in one process.

Both models get the same shape: backbone and action-expert widths, depths, MLP widths, heads, KV
heads and head width of the tiny OneTwoVLA; the same SigLIP-style vision tower (width, depth,
heads, patch size, so the same number of image tokens); the same image size, number of cameras,
vocabulary size (our locally built byte-level BPE tokenizer, whose ids both models read), chunk
length, action/state widths and number of Euler denoising steps; float32 on CPU.

LeRobot's pi0 hardcodes its two Gemma variants, eight attention heads (in the joint-attention
layer), a 257,152-token vocabulary and a hub tokenizer. The matched model is built in-process,
without network, by patching three module attributes of ``lerobot.policies.pi0.modeling_pi0``
while the policy is constructed (``get_gemma_config`` and the two Hugging Face model classes, whose
configs get our vocabulary and vision shape), and one at run time (the joint-attention layer's
``1 * 8 * head_dim`` reshape becomes ``num_heads * head_dim``). LeRobot 0.6.1 also calls
``transformers.masking_utils.create_causal_mask`` with keywords newer ``transformers`` releases
renamed; a keyword adapter is installed when needed (the mask is already 4-D, so it is passed
through unchanged). A consistency check confirms that LeRobot's cached denoising step equals its
uncached joint forward on the patched model.

Measured, round-robin so that other processes' load falls on both alike (paper Appendix,
"Deployment"):

* act-mode latency, batch 1: ours = ``encode_prefix`` + ``decision_logits`` + ``sample_actions``;
  theirs = ``PI0Policy.predict_action_chunk``.
* one training step (forward, backward, gradient clipping, AdamW step) at the same batch: ours on
  an all-``[BOA]`` batch (flow loss + decision loss, the same work as theirs) and on a mixed batch
  (half ``[BOR]`` samples with reasoning text, as OneTwoVLA trains); theirs = ``PI0Policy.forward``.

Ratios are per round (paired) with their median and IQR. Target: ours <= 0.8x theirs on both.
A ``torch.profiler`` table of the top operators of each side follows.

    .venv/bin/python benchmarks/vs_lerobot_pi0.py [--repeats 30] [--batch-size 32] [--threads 1]
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import inspect
import logging
import os
import sys
import textwrap
import warnings
from collections.abc import Iterator
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")

import torch  # noqa: E402
from tensordict import TensorDict  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_common import (  # noqa: E402
    Report,
    fmt_ms,
    fmt_ratio,
    paired_ratio,
    peak_rss_mib,
    time_rounds,
)
from bench_common import header_lines as _header  # noqa: E402

from onetwovla.data import keys  # noqa: E402
from onetwovla.data.prompt import prefix_text  # noqa: E402
from onetwovla.data.tokenizer import OneTwoTokenizer  # noqa: E402
from onetwovla.modules import OneTwoVLA, OneTwoVLAConfig, OneTwoVLALoss, VisionConfig  # noqa: E402

TARGET = 0.8
MATMUL_OPS = {
    "aten::mm",
    "aten::addmm",
    "aten::bmm",
    "aten::baddbmm",
    "aten::_scaled_dot_product_flash_attention_for_cpu",
    "aten::_scaled_dot_product_flash_attention_for_cpu_backward",
}
CAMERA_KEYS = ("observation.images.base", "observation.images.wrist")
INSTRUCTION = "put the red cube into the blue bowl, then the green cube into the yellow bowl"
REASONING = (
    "Plan: 1. red cube to blue bowl 2. green cube to yellow bowl. What I have done: nothing yet. "
    "Now I need to: pick up the red cube."
)


# ------------------------------------------------------------------------------- configurations
def matched_config(
    tokenizer: OneTwoTokenizer, vision_depth: int, horizon: int, steps: int
) -> OneTwoVLAConfig:
    """The tiny OneTwoVLA with a SigLIP-style tower (16 px patches: 16 tokens per 64 px camera, as
    many as the tiny CNN gives), no reference images and no state token in the prefix, i.e. exactly
    what pi0 can express."""
    vision = VisionConfig(
        kind="siglip", patch_size=16, width=128, depth=vision_depth, mlp_dim=512, num_heads=4
    )
    cfg = OneTwoVLAConfig.tiny(
        obs_mode="pixels",
        vision=vision,
        use_reference=False,
        state_token=False,
        num_cameras=2,
        image_size=64,
        action_horizon=horizon,
        num_flow_steps=steps,
    )
    # the tiny default's 512-row vocabulary (the local tokenizer uses the first ids only)
    return dataclasses.replace(cfg.with_tokenizer(tokenizer), vocab_size=max(512, tokenizer.vocab_size))


def shipped_pixels_config(tokenizer: OneTwoTokenizer, horizon: int, steps: int) -> OneTwoVLAConfig:
    """The tiny pixel model as shipped: FiLM CNN, current + reference images (2 x 2 cameras)."""
    cfg = OneTwoVLAConfig.tiny_pixels(action_horizon=horizon, num_flow_steps=steps).with_tokenizer(tokenizer)
    return dataclasses.replace(cfg, vocab_size=max(512, tokenizer.vocab_size))


def build_tokenizer() -> OneTwoTokenizer:
    """A byte-level BPE trained on a small task-language corpus (no hub tokenizer)."""
    colours = ("red", "blue", "green", "yellow", "purple", "orange", "white", "black")
    things = ("cube", "bowl", "plate", "cup", "bottle", "tomato", "egg", "pot", "shaker", "glass")
    verbs = ("put", "pick up", "place", "pour", "move", "stack", "open", "close")
    corpus = [INSTRUCTION, REASONING] * 4
    corpus += [
        f"{v} the {c} {t} next to the {d} {u}"
        for v in verbs
        for c in colours
        for t in things
        for d in colours[:3]
        for u in things[:3]
    ]
    return OneTwoTokenizer.build(corpus, vocab_size=512)


# ------------------------------------------------------------------------------- LeRobot pi0
def _install_runtime_patches(mp) -> None:
    """Joint-attention head count from the query tensor; ``create_causal_mask`` keyword adapter."""
    if not getattr(mp, "_onetwovla_heads_patched", False):
        src = inspect.getsource(mp.compute_layer_complete)
        hard = "1 * 8 * head_dim"
        if hard not in src:
            raise RuntimeError(
                f"{mp.__file__}: compute_layer_complete no longer contains {hard!r}; "
                "update the head-count patch for this LeRobot version"
            )
        code = compile(src.replace(hard, "query_states.shape[1] * head_dim"), mp.__file__, "exec")
        exec(code, mp.__dict__)  # redefines compute_layer_complete in LeRobot's module namespace
        mp._onetwovla_heads_patched = True
    from lerobot.policies import pi_gemma

    ccm = pi_gemma.create_causal_mask
    if "cache_position" not in inspect.signature(ccm).parameters and not getattr(ccm, "_adapter", False):

        def adapter(config, inputs_embeds, attention_mask, cache_position=None, past_key_values=None, **kw):
            del cache_position  # the newer signature derives it from the cache
            return ccm(
                config=config,
                inputs_embeds=inputs_embeds,
                attention_mask=attention_mask,
                cache=past_key_values,
                **kw,
            )

        adapter._adapter = True
        pi_gemma.create_causal_mask = adapter


@contextlib.contextmanager
def _construction_patches(mp, cfg: OneTwoVLAConfig) -> Iterator[None]:
    b, e, v = cfg.backbone, cfg.expert, cfg.vision
    shapes = {
        "gemma_2b": mp.GemmaConfig(b.width, b.depth, b.mlp_dim, b.num_heads, b.num_kv_heads, b.head_dim),
        "gemma_300m": mp.GemmaConfig(e.width, e.depth, e.mlp_dim, e.num_heads, e.num_kv_heads, e.head_dim),
    }
    orig = (mp.get_gemma_config, mp.PaliGemmaForConditionalGenerationWithPiGemma, mp.PiGemmaForCausalLM)
    paligemma_cls, expert_cls = orig[1], orig[2]

    def paligemma(config):
        config.vocab_size = config.text_config.vocab_size = cfg.vocab_size
        config.image_token_index = cfg.vocab_size - 1  # unused by pi0 (it embeds images itself)
        vc = config.vision_config
        vc.hidden_size, vc.num_hidden_layers, vc.intermediate_size = v.width, v.depth, v.mlp_dim
        vc.num_attention_heads, vc.patch_size = v.num_heads, v.patch_size
        config.projection_dim = vc.projection_dim = b.width
        config.text_config.num_image_tokens = (cfg.image_size // v.patch_size) ** 2
        return paligemma_cls(config)

    def expert(config):
        config.vocab_size = cfg.vocab_size
        return expert_cls(config)

    mp.get_gemma_config = shapes.__getitem__
    mp.PaliGemmaForConditionalGenerationWithPiGemma, mp.PiGemmaForCausalLM = paligemma, expert
    try:
        yield
    finally:
        mp.get_gemma_config, mp.PaliGemmaForConditionalGenerationWithPiGemma, mp.PiGemmaForCausalLM = orig


def build_lerobot_pi0(cfg: OneTwoVLAConfig):
    """LeRobot ``PI0Policy`` with ``cfg``'s shapes (float32, CPU, no network)."""
    from lerobot.configs import FeatureType, PolicyFeature
    from lerobot.policies.pi0 import modeling_pi0 as mp
    from lerobot.policies.pi0.configuration_pi0 import PI0Config

    if cfg.vision.kind != "siglip" or cfg.use_reference:
        raise ValueError("LeRobot's pi0 reads SigLIP tokens of the current images only")
    _install_runtime_patches(mp)
    S = cfg.image_size
    feats = {k: PolicyFeature(FeatureType.VISUAL, (3, S, S)) for k in CAMERA_KEYS[: cfg.num_cameras]}
    feats["observation.state"] = PolicyFeature(FeatureType.STATE, (cfg.state_dim,))
    pcfg = PI0Config(
        chunk_size=cfg.action_horizon,
        n_action_steps=cfg.action_horizon,
        num_inference_steps=cfg.num_flow_steps,
        max_state_dim=cfg.state_dim,
        max_action_dim=cfg.action_dim,
        image_resolution=(S, S),
        dtype="float32",
        device="cpu",
        input_features=feats,
        output_features={"action": PolicyFeature(FeatureType.ACTION, (cfg.action_dim,))},
    )
    with _construction_patches(mp, cfg):
        policy = mp.PI0Policy(pcfg)
    return policy


@torch.no_grad()
def check_lerobot_consistency(policy, batch: dict) -> float:
    """Max |v| difference between LeRobot's cached denoising step and its uncached joint forward.

    Both compute the velocity at the same (x_t, t) on the patched model; agreement shows the
    patches keep pi0's computation intact."""
    from lerobot.policies.common.vla_utils import make_att_2d_masks, prepare_attention_masks_4d

    m = policy.model
    policy.eval()
    images, img_masks = policy._preprocess_images(batch)
    tok, tmask = batch["observation.language.tokens"], batch["observation.language.attention_mask"]
    state = policy.prepare_state(batch)
    B, H = state.shape[0], policy.config.chunk_size
    g = torch.Generator().manual_seed(0)
    x_t = torch.randn(B, H, policy.config.max_action_dim, generator=g)
    t = torch.full((B,), 0.7)
    pre, pre_pad, pre_att = m.embed_prefix(images, img_masks, tok, tmask)
    m2d = prepare_attention_masks_4d(make_att_2d_masks(pre_pad, pre_att))
    m.paligemma_with_expert.paligemma.model.language_model.config._attn_implementation = "eager"
    _, kv = m.paligemma_with_expert.forward(
        attention_mask=m2d,
        position_ids=torch.cumsum(pre_pad, 1) - 1,
        past_key_values=None,
        inputs_embeds=[pre, None],
        use_cache=True,
    )
    v_cached = m.denoise_step(state, pre_pad, kv, x_t, t)
    suf, suf_pad, suf_att, _ = m.embed_suffix(state, x_t, t)
    pad = torch.cat([pre_pad, suf_pad], 1)
    att = torch.cat([pre_att, suf_att], 1)
    (_, out), _ = m.paligemma_with_expert.forward(
        attention_mask=prepare_attention_masks_4d(make_att_2d_masks(pad, att)),
        position_ids=torch.cumsum(pad, 1) - 1,
        past_key_values=None,
        inputs_embeds=[pre, suf],
        use_cache=False,
    )
    v_joint = m.action_out_proj(out[:, -H:])
    return float((v_cached - v_joint).abs().max())


# ------------------------------------------------------------------------------- inputs
def make_inputs(
    cfg: OneTwoVLAConfig, tok: OneTwoTokenizer, batch_size: int, text_len: int, mixed: bool, seed: int
) -> tuple[TensorDict, dict]:
    """One batch in both layouts: ours (keys.py TensorDict), theirs (LeRobot dict). Images, state,
    actions and prefix token ids are the same tensors; ``mixed`` makes even rows ``[BOR]`` samples
    with reasoning text (ours only: pi0 has no text target)."""
    g = torch.Generator().manual_seed(seed)
    B, C, S = batch_size, cfg.num_cameras, cfg.image_size
    images = torch.rand(B, C, 3, S, S, generator=g)
    ids, mask = tok.encode_prefix(prefix_text(INSTRUCTION), text_len)
    p_tok = torch.as_tensor(ids)[None].repeat(B, 1)
    p_mask = torch.as_tensor(mask)[None].repeat(B, 1)
    state = torch.randn(B, cfg.state_history, cfg.state_dim, generator=g)
    action = torch.randn(B, cfg.action_horizon, cfg.action_dim, generator=g)
    suffix_len = 48 if mixed else 1
    is_bor = (torch.arange(B) % 2 == 0) & mixed
    s_rows = []
    for bor in is_bor.tolist():
        reasoning = REASONING if bor else None
        s, s_m, r_m = tok.encode_suffix(tok.bor_id if bor else tok.boa_id, reasoning, suffix_len)
        s_rows.append((torch.as_tensor(s), torch.as_tensor(s_m), torch.as_tensor(r_m)))
    td = {
        keys.PREFIX_TOKENS: p_tok,
        keys.PREFIX_MASK: p_mask,
        keys.SUFFIX_TOKENS: torch.stack([r[0] for r in s_rows]),
        keys.SUFFIX_MASK: torch.stack([r[1] for r in s_rows]),
        keys.REASONING_MASK: torch.stack([r[2] for r in s_rows]),
        keys.DECISION: torch.where(is_bor, keys.BOR, keys.BOA),
        keys.STATE: state,
        keys.ACTION: action,
        keys.ACTION_IS_PAD: torch.zeros(B, cfg.action_horizon, dtype=torch.bool),
        keys.ACTION_MASK: ~is_bor,
    }
    if cfg.uses_pixels:
        td[keys.IMAGES] = images
        if cfg.use_reference:
            td[keys.REF_IMAGES] = images.clone()
    theirs = {CAMERA_KEYS[c]: images[:, c] for c in range(min(C, len(CAMERA_KEYS)))}
    theirs.update(
        {
            "observation.state": state[:, -1],
            "observation.language.tokens": p_tok,
            "observation.language.attention_mask": p_mask,
            "action": action,
        }
    )
    return TensorDict(td, batch_size=[B]), theirs


def trim_text(td: TensorDict) -> TensorDict:
    """Cut prefix and suffix text to the batch's longest real sequence, as this package's
    ``TrainingSampler`` (``trim_text=True``) and policy backend do; LeRobot's processor pads the
    prompt to ``tokenizer_max_length`` (48) instead."""
    td = td.clone()
    for tok_key, mask_key, extra in (
        (keys.PREFIX_TOKENS, keys.PREFIX_MASK, ()),
        (keys.SUFFIX_TOKENS, keys.SUFFIX_MASK, (keys.REASONING_MASK,)),
    ):
        width = int(td[mask_key].sum(1).max())
        for k in (tok_key, mask_key, *extra):
            td[k] = td[k][:, :width].clone()
    return td


# ------------------------------------------------------------------------------- measured calls
def ours_act(model: OneTwoVLA, td: TensorDict):
    def run():
        with torch.no_grad():
            cache = model.encode_prefix(td)
            model.decision_logits(cache).argmax(-1)
            return model.sample_actions(cache, td[keys.STATE])

    return run


def theirs_act(policy, batch: dict):
    def run():
        return policy.predict_action_chunk(batch)

    return run


def train_step(params, loss_fn, lr: float = 1e-4):
    opt = torch.optim.AdamW(params, lr=lr, betas=(0.9, 0.95), weight_decay=1e-4)
    params = [p for g in opt.param_groups for p in g["params"]]

    def run():
        loss = loss_fn()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, 1.0)
        opt.step()
        opt.zero_grad(set_to_none=True)
        return loss

    return run


def profile_top_ops(fn, label: str, n_calls: int, top: int) -> list[list[object]]:
    """Top operators by self CPU time over ``n_calls`` calls of ``fn`` (torch.profiler)."""
    from torch.profiler import ProfilerActivity, profile

    fn()
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(n_calls):
            fn()
    events = [e for e in prof.key_averages() if e.self_cpu_time_total > 0]
    total = sum(e.self_cpu_time_total for e in events)
    events.sort(key=lambda e: e.self_cpu_time_total, reverse=True)
    mat = sum(e.self_cpu_time_total for e in events if e.key in MATMUL_OPS)
    rows = [
        [
            label,
            e.key,
            e.count // n_calls,
            f"{e.self_cpu_time_total / n_calls / 1e3:.2f}",
            f"{100 * e.self_cpu_time_total / total:.1f}%",
        ]
        for e in events[:top]
    ]
    rows.append(
        [
            label,
            "all operators (matmul family)",
            sum(e.count for e in events) // n_calls,
            f"{total / n_calls / 1e3:.2f} ({mat / n_calls / 1e3:.2f})",
            f"100% ({100 * mat / total:.0f}%)",
        ]
    )
    return rows


def count_flops(fn) -> int:
    """Floating-point operations of one call (``torch.utils.flop_counter``: matmuls, convolutions,
    attention; element-wise work is not counted)."""
    from torch.utils.flop_counter import FlopCounterMode

    counter = FlopCounterMode(display=False)
    with counter:
        fn()
    return counter.get_total_flops()


def _verdict(ratio: float) -> str:
    return "met" if ratio <= TARGET else "MISSED"


def _params(m: torch.nn.Module) -> int:
    return sum(p.numel() for p in m.parameters())


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=30, help="timed rounds (latency; training gets a third)")
    p.add_argument("--batch-size", type=int, default=32, help="training batch (the trainer's default)")
    p.add_argument("--text-len", type=int, default=48, help="prefix text slots (LeRobot pads to 48)")
    p.add_argument("--horizon", type=int, default=8, help="action chunk length (tiny default)")
    p.add_argument("--flow-steps", type=int, default=10, help="Euler denoising steps")
    p.add_argument("--vision-depth", type=int, default=4, help="SigLIP-style tower depth (both models)")
    p.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    p.add_argument("--profile-calls", type=int, default=5)
    p.add_argument("--out-dir", type=Path, default=None, help="results folder (default benchmarks/results)")
    p.add_argument("--tiny", action="store_true", help="smoke mode: 3 rounds, batch 4, no profile")
    args = p.parse_args(argv)
    if args.tiny:
        args.repeats, args.batch_size, args.profile_calls = 3, 4, 0
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    logging.getLogger("lerobot").setLevel(logging.ERROR)
    warnings.filterwarnings("ignore", category=FutureWarning)

    rep = Report("vs_lerobot_pi0", args.out_dir)
    rep.add(
        *_header("OneTwoVLA vs LeRobot PI0Policy at a matched configuration", ["lerobot", "transformers"])
    )

    tok = build_tokenizer()
    cfg = matched_config(tok, args.vision_depth, args.horizon, args.flow_steps)
    ours = OneTwoVLA(cfg).eval()
    shipped = OneTwoVLA(shipped_pixels_config(tok, args.horizon, args.flow_steps)).eval()
    with contextlib.redirect_stdout(sys.stderr):
        theirs = build_lerobot_pi0(cfg)
    theirs.eval()

    td1, b1 = make_inputs(cfg, tok, 1, args.text_len, mixed=False, seed=1)
    td1_shipped, _ = make_inputs(shipped.config, tok, 1, args.text_len, mixed=False, seed=1)
    err = check_lerobot_consistency(theirs, b1)
    pw = theirs.model.paligemma_with_expert
    b, e, v = cfg.backbone, cfg.expert, cfg.vision
    n_real = int(td1[keys.PREFIX_MASK].sum())
    rep.add(
        "",
        "## Matched configuration",
        "",
        f"- backbone: width {b.width}, depth {b.depth}, MLP {b.mlp_dim}, heads {b.num_heads}, KV heads "
        f"{b.num_kv_heads}, head width {b.head_dim}; action expert: width {e.width}, MLP {e.mlp_dim}, "
        "same depth and heads",
        f"- vision: SigLIP-style ViT width {v.width}, depth {v.depth}, MLP {v.mlp_dim}, heads {v.num_heads}, "
        f"patch {v.patch_size} -> {v.tokens_per_image(cfg.image_size)} tokens per camera; "
        f"{cfg.num_cameras} cameras of {cfg.image_size}x{cfg.image_size}, no reference images",
        f"- text: {args.text_len} prefix slots ({n_real} real tokens of a local BPE tokenizer, vocabulary "
        f"{cfg.vocab_size}, the same ids for both); chunk {cfg.action_horizon}x{cfg.action_dim}, "
        f"{cfg.num_flow_steps} Euler steps, float32",
        f"- ours: {_params(ours) / 1e6:.2f} M parameters; LeRobot PI0Policy: {_params(theirs) / 1e6:.2f} M "
        f"(of which {_params(pw.gemma_expert.lm_head) / 1e6:.3f} M in the action expert's unused LM head)",
        "- differences that remain: ours reads 3 proprio rows (pi0: 1), runs the decision token through "
        "the backbone in training and reads the [BOA]/[BOR] logits; otherwise the same layer shapes",
        "- LeRobot patched-model check: cached denoising step vs uncached joint forward, "
        f"max |dv| = {err:.2e}",
        f"- also timed: our tiny pixel model as shipped (FiLM CNN, current + reference images, "
        f"{shipped.config.num_obs_tokens} image tokens, {_params(shipped) / 1e6:.2f} M parameters)",
    )
    if err > 1e-4:
        raise RuntimeError(f"patched LeRobot pi0 is inconsistent (max |dv| {err:.2e})")

    # ---- act-mode latency, batch 1
    trimmed = "text trimmed to the real tokens, as deployed"
    lat_fns = {
        "ours": ours_act(ours, td1),
        "theirs": theirs_act(theirs, b1),
        f"ours ({trimmed})": ours_act(ours, trim_text(td1)),
        "ours (shipped tiny pixels, trimmed)": ours_act(shipped, trim_text(td1_shipped)),
    }
    lat = time_rounds(lat_fns, args.repeats, warmup=2)
    lat_flops = {k: count_flops(fn) for k, fn in lat_fns.items()}
    # ---- one training step
    tdB, bB = make_inputs(cfg, tok, args.batch_size, args.text_len, mixed=False, seed=2)
    tdM, _ = make_inputs(cfg, tok, args.batch_size, args.text_len, mixed=True, seed=2)
    ours.train()
    theirs.train()
    # one joint pass over the tensors as given (the same tensors LeRobot gets); the trainer's split
    # into reasoning and action passes is timed on the mixed batch separately
    loss_ours = OneTwoVLALoss(ours, split_passes=False)
    loss_split = OneTwoVLALoss(ours)

    def ours_loss(td, loss=loss_ours):
        def f():
            out = loss(td)
            return out["loss_decision"] + out["loss_reasoning"] + out["loss_flow"]

        return f

    trimmed_train = "text trimmed as TrainingSampler does"
    train_fns = {
        "ours": train_step(ours.parameters(), ours_loss(tdB)),
        "theirs": train_step(theirs.parameters(), lambda: theirs.forward(bB)[0]),
        f"ours ({trimmed_train})": train_step(ours.parameters(), ours_loss(trim_text(tdB))),
        "ours (mixed [BOR]/[BOA] batch, trimmed)": train_step(ours.parameters(), ours_loss(trim_text(tdM))),
        "ours (mixed batch, reasoning and action samples in two passes, as the trainer runs)": train_step(
            ours.parameters(), ours_loss(trim_text(tdM), loss_split)
        ),
    }
    train = time_rounds(train_fns, max(3, args.repeats // 3), warmup=1)
    train_flops = {k: count_flops(fn) for k, fn in train_fns.items()}
    rows = []
    for name, ts, fl in (
        ("act latency, batch 1", lat, lat_flops),
        (f"training step, batch {args.batch_size}", train, train_flops),
    ):
        for k, v_ in ts.items():
            ratio = "1 (reference)" if k == "theirs" else fmt_ratio(v_, ts["theirs"])
            model = k if k != "theirs" else "LeRobot PI0Policy"
            rows.append(
                [name, model, fmt_ms(v_), ratio, f"{fl[k] / 1e9:.3f}", f"{fl[k] / fl['theirs']:.2f}x"]
            )
    rep.add("", "## Results (median, IQR over rounds; ratios paired per round)")
    rep.table(["measure", "model", "ms median (IQR)", "ours / theirs", "GFLOP per call", "FLOP ratio"], rows)
    act_r = paired_ratio(lat["ours"], lat["theirs"])[1]
    train_r = paired_ratio(train["ours"], train["theirs"])[1]
    act_d = paired_ratio(lat[f"ours ({trimmed})"], lat["theirs"])[1]
    train_d = paired_ratio(train[f"ours ({trimmed_train})"], train["theirs"])[1]
    verdict = [
        f"- act latency, same tensors: {act_r:.2f}x, {_verdict(act_r)}; as each package batches "
        f"(ours trimmed, LeRobot padded to {args.text_len}): {act_d:.2f}x, {_verdict(act_d)} "
        f"(target <= {TARGET}x)",
        f"- training step, same tensors: {train_r:.2f}x, {_verdict(train_r)}; as each package batches: "
        f"{train_d:.2f}x, {_verdict(train_d)} (target <= {TARGET}x)",
        f"- peak RSS of the process {peak_rss_mib():.0f} MiB; load average {os.getloadavg()[0]:.2f} "
        "at the end (shared CPUs: absolute times are noisy, paired ratios less so)",
    ]
    rep.add("## Targets", "", *verdict)

    # ---- profiles
    if args.profile_calls:
        top = 8
        ours.eval()
        theirs.eval()
        prof_rows = profile_top_ops(ours_act(ours, td1), "ours act", args.profile_calls, top)
        prof_rows += profile_top_ops(theirs_act(theirs, b1), "theirs act", args.profile_calls, top)
        ours.train()
        theirs.train()
        n = max(1, args.profile_calls // 2)
        prof_rows += profile_top_ops(train_step(ours.parameters(), ours_loss(tdB)), "ours train", n, top)
        prof_rows += profile_top_ops(
            train_step(theirs.parameters(), lambda: theirs.forward(bB)[0]), "theirs train", n, top
        )
        rep.add("", "## Profile (torch.profiler, self CPU time per call, top operators)")
        rep.table(["call", "operator", "calls", "self ms", "share"], prof_rows)
        diag = []
        for label in ("ours train", "theirs train", "ours act", "theirs act"):
            mine = [r for r in prof_rows if r[0] == label]
            diag.append(
                f"{label}: top operator {mine[0][1]} ({mine[0][4]} of self time), matmul family "
                f"{mine[-1][4].split('(')[-1].rstrip(')')}"
            )
        fl = train_flops["ours"] / train_flops["theirs"]
        rep.add(
            "## Diagnosis",
            "",
            f"- training step: time ratio {train_r:.2f}x against FLOP ratio {fl:.2f}x (same tensors), "
            f"{train_d:.2f}x against {train_flops[f'ours ({trimmed_train})'] / train_flops['theirs']:.2f}x "
            "(trimmed)"
            + (
                ": the time ratio follows the FLOP ratio (the same matrix multiplies dominate both sides), "
                "so 0.8x needs about 0.8x the FLOPs"
                if abs(train_r - fl) < 0.1
                else ""
            ),
            f"- act mode: time ratio {act_r:.2f}x at FLOP ratio "
            f"{lat_flops['ours'] / lat_flops['theirs']:.2f}x: "
            "batch-1 inference is bound by per-operator overhead, where ours runs fewer operators",
            *(f"- {d}" for d in diag),
        )

    _plot(rep, lat, train, args.batch_size)
    rep.write()


def _plot(rep: Report, lat: dict, train: dict, batch_size: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4.4))
    for ax, data, title in (
        (axes[0], lat, "act-mode latency, batch 1"),
        (axes[1], train, f"training step, batch {batch_size}"),
    ):
        names = list(data)
        ax.boxplot([[t * 1e3 for t in data[k]] for k in names], showfliers=False)
        labels = ["\n".join(textwrap.wrap(n.replace("theirs", "LeRobot PI0Policy"), 20)) for n in names]
        ax.set_xticks(range(1, len(names) + 1), labels, fontsize=6)
        ax.set_ylabel("ms")
        ax.set_title(title)
    fig.tight_layout()
    path = rep.figure_path("boxplot")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    rep.add(f"![timings]({path.name})")


if __name__ == "__main__":
    main()
