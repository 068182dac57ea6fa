"""Does the policy's first reasoning name the right object? Open-World grounding per catalogue split
(paper Sec. 4.4: "the reasoning must reveal the object's explicit name"; actions follow reasoning,
appendix "Reasoning-Compliant Actions").

For held-out Open-World scenes with the target drawn from each split in turn (distractors seen in
robot data), the trained model reads the first observation's object rows and the instruction, is
forced to reason (as Algorithm 1 does at the episode start), and decodes greedily; the episode
counts as grounded when the reasoning names the target ("I need to pick up the <target>...").

    MUJOCO_GL=egl .venv/bin/python benchmarks/open_world_reasoning.py \\
        --run onetwovla=runs/open_world/grounding_open_world/onetwovla \\
        --run onetwovla_vl=runs/open_world/grounding_open_world/onetwovla_vl --scenes 100
"""

from __future__ import annotations

import argparse
import json
import os
import re

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")

SPLITS = ("seen_robot", "seen_vl_only", "unseen")
NAMED = re.compile(r"I need to pick up (?:the )?(.+?)(?:,| which| located| sitting|\.|$)")


def probe(model_dir, split: str, scenes: int, seed_base: int, batch: int = 25) -> dict:
    import gymnasium as gym
    import torch

    import onetwovla.envs  # noqa: F401
    from onetwovla.data.prompt import prefix_text
    from onetwovla.eval.recipe import load_backend
    from onetwovla.policy.backend import ObsBatch

    backend, _ = load_backend(model_dir, {"max_reasoning_tokens": 96})
    env = gym.make("onetwovla/GroundingOpenWorld-v0", render_cameras=False, target_splits=[split])
    k = backend.cfg.max_objects
    hits, by_type, examples = 0, {}, []
    rows, texts, targets, types = [], [], [], []

    def flush():
        nonlocal hits
        if not rows:
            return
        objects = torch.as_tensor(np.stack(rows))
        state = torch.zeros(len(rows), backend.state_history, backend.cfg.state_dim)
        cache, _ = backend.encode(ObsBatch(state, objects, objects), texts)
        out, _ = backend.reason(cache)
        for text, target, kind in zip(out, targets, types):
            m = NAMED.search(text)
            ok = m is not None and m.group(1).strip().lower() == target.lower()
            hits += ok
            t = by_type.setdefault(kind, [0, 0])
            t[0] += ok
            t[1] += 1
            if len(examples) < 3:
                examples.append({"target": target, "reasoning": text, "grounded": ok})
        rows.clear(), texts.clear(), targets.clear(), types.clear()

    for i in range(scenes):
        obs, info = env.reset(seed=seed_base + i)
        r = np.zeros((k, obs["objects"].shape[1]), np.float32)
        n = min(k, len(obs["objects"]))
        r[:n] = obs["objects"][:n]
        rows.append(r)
        texts.append(prefix_text(obs["instruction"]))
        targets.append(info["target"])
        types.append(info["reference_type"])
        if len(rows) == batch:
            flush()
    flush()
    env.close()
    return {
        "grounded": hits,
        "scenes": scenes,
        "rate": hits / scenes,
        "by_type": {t: f"{a}/{b}" for t, (a, b) in sorted(by_type.items())},
        "examples": examples,
    }


def markdown(table: dict) -> str:
    lines = ["| method | seen in robot data | seen only in VL data | unseen |", "|---|---|---|---|"]
    for name, per in table.items():
        cells = [f"{per[s]['grounded']}/{per[s]['scenes']} ({100 * per[s]['rate']:.0f}%)" for s in SPLITS]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    import torch

    from onetwovla.train.checkpoint import deployable_model_dir

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", action="append", required=True, help="name=run_dir (repeatable)")
    ap.add_argument("--scenes", type=int, default=100)
    ap.add_argument("--seed-base", type=int, default=2_000_000, help="held out: collection uses small seeds")
    ap.add_argument("--out", default=None, help="write the JSON here")
    args = ap.parse_args()
    torch.set_num_threads(1)
    table = {}
    for spec in args.run:
        name, run = spec.split("=", 1)
        table[name] = {s: probe(deployable_model_dir(run), s, args.scenes, args.seed_base) for s in SPLITS}
    print(markdown(table))
    print(json.dumps(table, indent=1))
    if args.out:
        with open(args.out, "w") as f:
            json.dump(table, f, indent=1)


if __name__ == "__main__":
    main()
