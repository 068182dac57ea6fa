"""Time to synthesize the paper's 16,000 vision-language samples (paper Sec. 3.3) on this machine.

    MUJOCO_GL=egl .venv/bin/python benchmarks/vl_synthesis.py [--samples 16000] [--root /tmp/vl16k]

Prints the wall time, samples per second, the bytes written and the pairs per reference type.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")


def main() -> None:
    import torch
    from tqdm import tqdm

    from onetwovla.vl.generator import VLConfig, write_vl_dataset

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=16_000)
    ap.add_argument("--image-size", type=int, default=64)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--root", default=None, help="output folder (default: a temporary one, deleted)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    root = Path(args.root) if args.root else Path(tempfile.mkdtemp(prefix="vl-bench-")) / "vl"
    if root.exists():
        shutil.rmtree(root)
    cfg = VLConfig(num_samples=args.samples, image_size=args.image_size, seed=args.seed)
    t0 = time.perf_counter()
    with tqdm(total=cfg.num_samples, desc="synthesize", unit="img") as bar:
        summary = write_vl_dataset(root, cfg, progress=bar.update)
    wall = time.perf_counter() - t0
    size = sum(p.stat().st_size for p in root.rglob("*") if p.is_file())
    t1 = time.perf_counter()
    from onetwovla.vl.generator import VLDataset

    n = len(VLDataset(root).source())
    load = time.perf_counter() - t1
    out = {
        "samples": summary["samples"],
        "wall_s": round(wall, 1),
        "samples_per_s": round(summary["samples"] / wall, 1),
        "bytes": size,
        "load_as_frame_source_s": round(load, 1),
        "loaded": n,
        "kinds": summary["kinds"],
        "pair_types": summary["pair_types"],
        "interaction_images": summary["interaction_images"],
        "root": str(root),
    }
    print(json.dumps(out, indent=1))
    if not args.root:
        shutil.rmtree(root.parent)


if __name__ == "__main__":
    main()
