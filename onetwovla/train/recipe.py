"""Train one method on one task from a recipe (``recipes/``: task file x method file).

The recipe is a plain mapping (Hydra's composed config as a dict)::

    task:   name, dataset dir, env switches, reasoning fields          (recipes/task/*.yaml)
    method: name, prefix mode (reasoning | instruction | next_step),
            loss weights, policy settings                              (recipes/method/*.yaml)
    model:  size (tiny | tiny_pixels | pi0), config overrides
    sample: SampleConfig fields;  train: TrainConfig fields
    run_dir, val_fraction, vocab_size, threads

Derived sizes (vocabulary, special ids, object rows and width, proprio and action widths) are
read from the dataset and the tokenizer here, not written in the recipe. The deployable
checkpoint ``<run_dir>/checkpoints/step_*/model/`` holds the model (safetensors + config JSON), its
tokenizer directory and ``policy.json`` (method, prefix mode, proprio offsets, and the sampling and
supervision rules it was trained with) for ``onetwovla-eval``.
"""

from __future__ import annotations

import json
import logging
import shutil
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import MISSING, asdict, fields, replace
from pathlib import Path

import numpy as np
import torch

from onetwovla.data.annotation import EpisodeAnnotation
from onetwovla.data.prompt import human_line, prefix_text, robot_line
from onetwovla.data.samples import FrameSource, SampleConfig, TrainingSampler
from onetwovla.data.supervision import SupervisionConfig
from onetwovla.data.tokenizer import OneTwoTokenizer
from onetwovla.train.checkpoint import latest_checkpoint
from onetwovla.train.config import TrainConfig
from onetwovla.train.trainer import Trainer, TrainResult

log = logging.getLogger(__name__)

POLICY_FILE = "policy.json"
RECIPE_FILE = "recipe.json"  # the resolved recipe of a run's latest launch, in its run folder
# what the trainer reads of a method file (the rest is inference: policy, backend, timing, dual)
_METHOD_TRAINING_KEYS = ("name", "prefix_mode", "model_overrides", "loss", "supervision", "vl")
# train options that size or log a run without changing what its steps compute
_TRAIN_BOOKKEEPING = (
    "steps",
    "time_limit_s",
    "time_budget_s",
    "log_every",
    "val_every",
    "val_batches",
    "checkpoint_every",
    "keep_checkpoints",
    "logger",
    "device",
    "calibration_steps",
    "recalibrate_every",
)


def corpus(annotations: Iterable[EpisodeAnnotation]) -> list[str]:
    """Every text a model trained on these episodes reads or writes (for the tokenizer)."""
    out: list[str] = []
    for ann in annotations:
        out.append(prefix_text(ann.instruction))
        for iv in ann.intervals:
            for r in (iv.reasoning, iv.updated, iv.outdated):
                if r is not None:
                    out.append(r.render())
            out.extend(iv.interaction)
            if iv.question is not None:
                out += [
                    robot_line(iv.question.question),
                    human_line(iv.question.answer),
                    iv.question.after_answer.render(),
                ]
            if iv.intervention is not None:
                out.append(human_line(iv.intervention.utterance))
            for g in iv.grounding:
                out.append(prefix_text(g.instruction))
                out += [r.render() for r in (g.reasoning, g.updated) if r is not None]
    return out


def vision_language_source(method: Mapping) -> FrameSource | None:
    """The synthetic vision-language shard set named by ``method.vl.data`` (OneTwoVLA-VL, paper
    Sec. 3.3) as a second sampler source, read directly (no merge into the robot dataset);
    ``method.vl.limit`` keeps its first samples. None when the method names no such data."""
    vl = method.get("vl") or {}
    path = vl.get("data")
    if not path:
        return None
    from onetwovla.vl.generator import VLDataset

    root = Path(path)
    if not (root / "meta.json").exists():
        raise FileNotFoundError(
            f"method.vl.data {root} holds no vision-language data set (no meta.json): make it with "
            f"onetwovla-synth-vl root={root}"
        )
    limit = vl.get("limit")
    return VLDataset(root).source(limit=None if limit is None else int(limit))


def build_tokenizer(
    kind: str, texts: list[str], vocab_size: int, isolate: Sequence[str] = ()
) -> OneTwoTokenizer:
    """``phrase`` (merges across words, see :mod:`onetwovla.train.phrase_tokenizer`) or ``word``
    (``OneTwoTokenizer.build``); ``isolate``: names kept apart from their neighbours (the recipes'
    ``object_names``)."""
    if kind == "phrase":
        from onetwovla.train.phrase_tokenizer import build_phrase_tokenizer

        return build_phrase_tokenizer(texts, vocab_size, isolate=isolate)
    if kind == "word":
        return OneTwoTokenizer.build(texts, vocab_size=vocab_size, isolate=isolate)
    raise ValueError(f"tokenizer must be 'phrase' or 'word', got {kind!r}")


def split_source(
    src: FrameSource, val_fraction: float, seed: int = 0
) -> tuple[FrameSource, FrameSource | None]:
    """Hold out whole episodes (at least one when ``val_fraction > 0`` and there are two or more)."""
    n_ep = len(src.bounds)
    n_val = int(round(val_fraction * n_ep))
    if val_fraction > 0 and n_ep >= 2:
        n_val = max(1, n_val)
    n_val = min(n_val, n_ep - 1)
    if n_val <= 0:
        return src, None
    order = np.random.default_rng(seed).permutation(n_ep)
    val_eps = set(order[:n_val].tolist())

    train_eps = [e for e in range(n_ep) if e not in val_eps]
    return src.subset(train_eps, f"{src.name}:train"), src.subset(sorted(val_eps), f"{src.name}:val")


class ResumableSampler:
    """A ``TrainingSampler`` whose random state is saved with the training checkpoints."""

    def __init__(self, inner: TrainingSampler) -> None:
        self.inner = inner

    def sample(self, batch_size: int):
        return self.inner.sample(batch_size)

    def state_dict(self) -> dict:
        return {"mixture": self.inner.buffer.sampler.state_dict(), "rng": self.inner.rng.bit_generator.state}

    def load_state_dict(self, state: Mapping) -> None:
        self.inner.buffer.sampler.load_state_dict(state["mixture"])
        self.inner.rng.bit_generator.state = state["rng"]


def model_config(
    size: str,
    tok: OneTwoTokenizer,
    sampler: TrainingSampler,
    sample_cfg: SampleConfig,
    overrides: Mapping | None = None,
    object_names: bool = False,
    object_mentions: bool = False,
):
    """The model configuration of a recipe. ``object_names``: object tokens carry their catalogue
    category's name embedding (``OneTwoVLAConfig.category_tokens``); ``object_mentions``: where the
    prefix names it (``OneTwoVLAConfig.mention_tokens``). Either needs ``tok`` built with the names
    isolated (:func:`category_names`)."""
    from onetwovla.envs.catalogue import NUM_CATEGORIES

    maker = _config_maker(size)
    images = sampler.sources[0].images  # (N, C, H, W, 3) when the batches carry frames
    frames = {"num_cameras": images.shape[1], "image_size": images.shape[2]} if sampler.has_images else {}
    derived = dict(
        max_objects=max(1, sampler.max_objects),
        object_dim=max(3, sampler.object_dim),
        num_object_categories=NUM_CATEGORIES,
        state_dim=sampler.proprio_dim,
        action_dim=sampler.action_dim,
        action_horizon=sample_cfg.action_horizon,
        state_history=len(sample_cfg.state_offsets),
        **frames,
        max_prefix_len=sample_cfg.max_prefix_len,
        max_suffix_len=sample_cfg.max_suffix_len,
        context_scene=sample_cfg.context_scene,
        context_plan=sample_cfg.context_plan,
    )
    over = dict(overrides or {})
    for name in ("context_scene", "context_plan"):
        if name in over and bool(over[name]) != getattr(sample_cfg, name):
            raise ValueError(
                f"model.overrides.{name}: the prefix layout is the sampler's; set sample.{name} "
                f"(sample.{name}=false) and the model follows it"
            )
    if sampler.object_dim == 0:  # no object rows: a task file's object-row options do not apply
        for name in ("reference_blank_columns", "object_near_columns", "object_near_scales"):
            over.pop(name, None)
    for name in ("reference_blank_columns", "object_near_columns"):
        if name in over:
            over[name] = _object_columns(over[name], sampler.object_dim, name)
    if "vision" in over and isinstance(over["vision"], Mapping):
        from onetwovla.modules import VisionConfig

        v = dict(over["vision"])
        if "cnn_channels" in v:
            v["cnn_channels"] = tuple(v["cnn_channels"])
        over["vision"] = VisionConfig(**v)
    derived.update(over)
    mcfg = maker(**derived).with_tokenizer(tok)
    if mcfg.uses_pixels and not sampler.has_images:
        bare = [src.name for src in sampler.sources if src.images is None]
        raise ValueError(
            f"model.size={size} (obs_mode {mcfg.obs_mode}) reads camera frames, but {bare} hold none: "
            "collect the dataset with cameras (onetwovla-collect cameras=true)"
        )
    if (object_names or object_mentions) and sampler.object_dim > 0:
        names = category_names()  # ids 1..len(names); NUM_CATEGORIES keeps one more, unnamed
        ids = tuple(
            tuple(tok.name_ids(names[c - 1])) if c <= len(names) else () for c in range(1, NUM_CATEGORIES + 1)
        )
        if object_names:
            mcfg = replace(mcfg, category_tokens=ids)
        if object_mentions:
            mcfg = replace(mcfg, mention_tokens=ids, line_break_tokens=tuple(tok.line_break_ids()))
    return mcfg


def _config_maker(size: str):
    """The ``OneTwoVLAConfig`` constructor of ``model.size``."""
    from onetwovla.modules import OneTwoVLAConfig

    makers = {
        "tiny": OneTwoVLAConfig.tiny,
        "tiny_pixels": OneTwoVLAConfig.tiny_pixels,
        "pi0": OneTwoVLAConfig.pi0,
    }
    if size not in makers:
        raise ValueError(f"model.size must be one of {sorted(makers)}, got {size!r}")
    return makers[size]


def reads_pixels(size: str, overrides: Mapping | None = None) -> bool:
    """Whether the recipe's model (``model.size`` with its ``OneTwoVLAConfig`` overrides) reads camera
    frames: the training data's frames are decoded only then."""
    mode = {k: v for k, v in dict(overrides or {}).items() if k == "obs_mode"}
    return _config_maker(size)(**mode).uses_pixels


def uses_object_mentions(cfg: Mapping) -> bool:
    """Whether a recipe's object tokens carry where the prefix names them
    (``OneTwoVLAConfig.mention_tokens``): the top-level ``object_mentions`` where it is set, else
    the task file's (off where neither says)."""
    value = cfg.get("object_mentions")
    if value is None:
        value = (cfg.get("task") or {}).get("object_mentions", False)
    return bool(value)


def category_names() -> list[str]:
    """The catalogue's category names, in category-id order (what ``object_names`` isolates)."""
    from onetwovla.envs.catalogue import CATALOGUE

    return [e.name for e in CATALOGUE]


def _object_columns(columns, object_dim: int, option: str = "reference_blank_columns") -> tuple[int, ...]:
    """Object-row column indices from names of ``onetwovla.envs.base.OBJECT_COLUMNS`` (or indices)."""
    from onetwovla.envs.base import OBJECT_COLUMNS

    out = []
    for c in columns:
        if isinstance(c, str):
            if object_dim != len(OBJECT_COLUMNS):
                raise ValueError(
                    f"{option} (+model.overrides.{option}, or a method or task "
                    f"file's model_overrides): column {c!r} is named after the "
                    f"simulator's {len(OBJECT_COLUMNS)}-column object rows, but the dataset's rows "
                    f"have {object_dim} columns; give indices instead, or [] (off)"
                )
            if c not in OBJECT_COLUMNS:
                raise ValueError(
                    f"{option}: no object-row column {c!r} (columns: {', '.join(OBJECT_COLUMNS)})"
                )
            out.append(OBJECT_COLUMNS.index(c))
        else:
            out.append(int(c))
    return tuple(out)


def model_overrides(cfg: Mapping) -> dict:
    """``OneTwoVLAConfig`` overrides of a recipe: the method file's ``model_overrides`` (the
    baselines keep pi0's layout: ``state_token: false, use_reference: false``), then the task
    file's (what the task's observations need, for every method: TomatoEgg's
    ``object_category_norm``), then ``model.overrides`` (the command line's
    ``+model.overrides.<field>=``): later wins."""
    return {
        **dict(cfg.get("method", {}).get("model_overrides") or {}),
        **dict(cfg.get("task", {}).get("model_overrides") or {}),
        **dict(cfg.get("model", {}).get("overrides") or {}),
    }


def _sample_config(cfg: Mapping, prefix_mode: str, seed: int) -> SampleConfig:
    """The sampler options of a recipe. Supervision rules come from the method file, then the task
    file, then ``sample.supervision`` (the command line's ``+sample.supervision.<rule>=``): later wins."""
    s = dict(cfg.get("sample", {}))
    sup: dict = {}
    for part in (cfg.get("method", {}).get("supervision"), cfg.get("task", {}).get("supervision")):
        sup.update(part or {})
    sup.update(s.pop("supervision", {}) or {})
    sup["prefix_mode"] = prefix_mode
    if "state_offsets" in s:
        s["state_offsets"] = tuple(s["state_offsets"])
    return SampleConfig(**s, seed=seed, supervision=SupervisionConfig(**sup))


def _sample_settings(sample: Mapping | None) -> dict | None:
    """The recipe's ``sample`` block without the keys at ``SampleConfig``'s defaults, so a run saved
    before an option existed compares equal to one that sets it to its default."""
    if sample is None:
        return None

    def plain(v):
        return json.loads(json.dumps(v, default=str))

    defaults = {f.name: plain(f.default) for f in fields(SampleConfig) if f.default is not MISSING}
    return {k: v for k, v in sample.items() if k not in defaults or plain(v) != defaults[k]}


def training_settings(cfg: Mapping) -> dict:
    """What of a resolved recipe decides the model a training run makes: the dataset, the task's
    supervision rules, the method's training keys, model, sampling, tokenizer and the optimiser
    (not how long it runs, nor how it logs). Two runs of equal settings and steps are the same run."""
    method, task = cfg.get("method", {}), cfg.get("task", {})
    return {
        "dataset": task.get("dataset"),
        "task_supervision": task.get("supervision"),
        **({"task_model_overrides": task["model_overrides"]} if task.get("model_overrides") else {}),
        "method": {k: method.get(k) for k in _METHOD_TRAINING_KEYS},
        "model": cfg.get("model"),
        "sample": _sample_settings(cfg.get("sample")),
        "train": {k: v for k, v in (cfg.get("train") or {}).items() if k not in _TRAIN_BOOKKEEPING},
        **{k: cfg.get(k) for k in ("tokenizer", "vocab_size", "object_names", "val_fraction")},
        "object_mentions": uses_object_mentions(cfg),
    }


def settings_differences(saved, wanted, path: str = "") -> list[str]:
    """Where two nested settings differ, as ``key: saved -> wanted``."""
    if isinstance(saved, dict) and isinstance(wanted, dict):
        out = []
        for k in sorted(set(saved) | set(wanted), key=str):
            out += settings_differences(saved.get(k), wanted.get(k), f"{path}.{k}" if path else str(k))
        return out
    return [] if saved == wanted else [f"{path}: {saved!r} -> {wanted!r}"]


def recorded_differences(recipe: str | Path, settings: Mapping) -> list[str]:
    """Where the :func:`training_settings` saved in the recipe file ``recipe`` differ from
    ``settings`` (compared as saved, through JSON: tuples become lists)."""
    saved = training_settings(json.loads(Path(recipe).read_text()))
    return settings_differences(saved, json.loads(json.dumps(settings, default=str)))


def check_resume(run_dir: str | Path, cfg: Mapping) -> None:
    """Raise if ``run_dir`` holds a checkpoint that ``cfg`` would resume but the run's recipe file
    says it was trained with other :func:`training_settings` (more steps, another time budget or
    logging are fine). A run without a recipe file (older) resumes as before."""
    run_dir = Path(run_dir)
    recipe = run_dir / RECIPE_FILE
    if latest_checkpoint(run_dir) is None or not recipe.is_file():
        return
    diff = recorded_differences(recipe, training_settings(cfg))
    if diff:
        raise ValueError(
            f"{recipe}: this run's checkpoints were trained with other settings than this command's "
            f"({'; '.join(diff[:4])}{'; ...' if len(diff) > 4 else ''}): give it another run_dir or root, "
            "or remove that run to start over"
        )


def train_from_recipe(cfg: Mapping, progress: bool = False) -> TrainResult:
    """Build data, tokenizer, model, loss and trainer from ``cfg`` and train (resuming if possible)."""
    from onetwovla.modules import OneTwoVLA, OneTwoVLALoss

    torch.set_num_threads(int(cfg.get("threads", 1)))
    task, method = cfg["task"], cfg["method"]
    run_dir = Path(cfg["run_dir"])
    run_dir.mkdir(parents=True, exist_ok=True)
    data_dir = Path(task["dataset"])
    if not data_dir.exists():
        raise FileNotFoundError(
            f"task.dataset {data_dir} does not exist: collect it first (onetwovla-collect)"
        )
    tcfg = TrainConfig.from_dict(dict(cfg.get("train", {})))
    check_resume(run_dir, cfg)
    (run_dir / RECIPE_FILE).write_text(json.dumps(cfg, indent=2, default=str))
    object_names = bool(cfg.get("object_names", False))
    mentions = uses_object_mentions(cfg)

    size, overrides = cfg.get("model", {}).get("size", "tiny"), model_overrides(cfg)
    src = FrameSource.from_dataset(data_dir, images=reads_pixels(size, overrides))
    train_src, val_src = split_source(src, float(cfg.get("val_fraction", 0.1)), seed=tcfg.seed)
    vl_src = vision_language_source(method)
    tok_dir = run_dir / "tokenizer"
    if (tok_dir / "tokenizer.json").exists() or (tok_dir / "onetwovla_tokenizer.json").exists():
        tok = OneTwoTokenizer.load(tok_dir)
    else:
        anns = [*src.annotations, *(vl_src.annotations if vl_src is not None else ())]
        tok = build_tokenizer(
            cfg.get("tokenizer", "phrase"),
            corpus(anns),
            int(cfg.get("vocab_size", 1024)),
            isolate=category_names() if object_names or mentions else (),
        )
        tok.save(tok_dir)
    scfg = _sample_config(cfg, method["prefix_mode"], tcfg.seed)
    # the replay buffers' memmaps live in the run folder, so a killed run's are removed when it resumes
    scratch = run_dir / "scratch"
    shutil.rmtree(scratch, ignore_errors=True)
    sampler = TrainingSampler(
        [train_src] if vl_src is None else [train_src, vl_src], tok, scfg, scratch_dir=scratch / "train"
    )
    # validation: held-out robot episodes (a separate vision-language source has no held-out part)
    # (every held-out frame alike: the validation loss stays comparable across the frame weights)
    val_cfg = replace(
        scfg,
        seed=tcfg.seed + 1,
        max_objects=sampler.max_objects,
        reasoning_frame_weight=1.0,
        failure_frame_weight=1.0,
    )
    if vl_src is not None:
        val_cfg = replace(val_cfg, vl_ratio=0.0)
    val = None if val_src is None else TrainingSampler([val_src], tok, val_cfg, scratch_dir=scratch / "val")

    mcfg = model_config(size, tok, sampler, scfg, overrides, object_names, mentions)
    torch.manual_seed(tcfg.seed)  # the initial weights follow the run's seed (a resumed run loads its own)
    model = OneTwoVLA(mcfg)
    model.set_normalization(sampler.stats())
    loss = OneTwoVLALoss(model, **dict(method.get("loss", {})))
    policy_meta = {
        "task": task["name"],
        "method": method["name"],
        "prefix_mode": method["prefix_mode"],
        "state_offsets": list(scfg.state_offsets),
        "dataset": str(data_dir),
        "train_episodes": len(train_src.bounds),
        "val_episodes": 0 if val_src is None else len(val_src.bounds),
        # how the samples were drawn (supervision rules included): a checkpoint says what trained it
        "sample": asdict(scfg),
    }

    def export(m, directory: Path) -> None:
        m.save_pretrained(directory, tokenizer=tok)
        (Path(directory) / POLICY_FILE).write_text(json.dumps(policy_meta, indent=2))

    log.info(
        "training %s on %s: %d parameters, %d train / %s val episodes, %d frames",
        method["name"],
        task["name"],
        model.num_parameters(),
        len(train_src.bounds),
        policy_meta["val_episodes"],
        sampler.num_robot_frames,
    )
    trainer = Trainer(
        model,
        loss,
        ResumableSampler(sampler),
        run_dir,
        tcfg,
        val_sampler=ResumableSampler(val) if val is not None else None,
        extra_meta={"policy": policy_meta},
        progress=progress,
        export=export,
    )
    try:
        return trainer.fit()
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
