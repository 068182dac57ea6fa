"""``onetwovla-annotate``: annotate a LeRobot dataset with reasoning intervals and their content
(paper Sec. 3.2, two stages), writing it into the dataset and as the authors' ``cot.json``.

    onetwovla-annotate root=datasets/tomato_egg plan=plan.json
    onetwovla-annotate root=... plan=plan.json annotator=vlm vlm=mypkg.models:make_vlm captioner=vlm

* ``plan``: a JSON file with the instruction, the K subtasks and optional interaction turns
  (``onetwovla.annotate.plan``);
* ``annotator``: ``gripper`` (default; gripper open/close events and pauses in the proprio, no model)
  or ``vlm`` (the paper's way: the prompt with the augmented plan and ``num_frames`` = 32
  subsampled frames of ``camera``);
* ``captioner``: ``objects`` (the simulator's own words, from the stored object rows), ``vlm``
  or ``none`` (reasoning without a scene line);
* ``vlm``: ``module:callable`` returning an object with ``generate(prompt, images) -> str``;
* ``cot``: where ``cot.json`` goes (default ``<root>/cot.json``; ``none`` to skip).
"""

from __future__ import annotations

import importlib
import json
import logging
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import hydra
from hydra.core.config_store import ConfigStore
from omegaconf import OmegaConf

log = logging.getLogger(__name__)


@dataclass
class AnnotateConfig:
    """Options of ``onetwovla-annotate`` (every field is a Hydra override ``name=value``)."""

    root: str = "???"  # the LeRobot dataset folder
    plan: str = "???"  # plan JSON file
    annotator: str = "gripper"  # gripper | vlm
    captioner: str = "objects"  # objects | vlm | none
    vlm: str | None = None  # module:callable building the vision-language model
    num_frames: int = 32  # frames shown to the VLM annotator (paper: N = 32)
    camera: str = "base"  # camera whose images the VLM sees
    reasoning_frames: int = 4  # length of each reasoning interval in frames
    proprio_key: str | None = None  # default: observation.proprio, else observation.state
    cot: str | None = None  # cot.json path (default <root>/cot.json; "none" skips it)
    write: bool = True  # store the annotation inside the dataset
    hydra: Any = field(default_factory=lambda: {"run": {"dir": "."}, "output_subdir": None})
    defaults: list[Any] = field(
        default_factory=lambda: [
            "_self_",
            {"override hydra/hydra_logging": "disabled"},
            {"override hydra/job_logging": "disabled"},
        ]
    )


def load_object(spec: str):
    """``"package.module:name"`` -> the object (called if it is a class or function)."""
    if ":" not in spec:
        raise ValueError(f"vlm={spec!r}: expected 'module:callable'")
    mod, name = spec.split(":", 1)
    obj = getattr(importlib.import_module(mod), name)
    return obj() if callable(obj) and not hasattr(obj, "generate") else obj


def run(cfg: AnnotateConfig) -> dict:
    from tqdm import tqdm

    from onetwovla.annotate.captioners import FixedCaptioner, ObjectRowCaptioner, VLMCaptioner
    from onetwovla.annotate.dataset import FolderReader, annotate_views, write_annotations
    from onetwovla.annotate.intervals import GripperPauseAnnotator, VLMIntervalAnnotator
    from onetwovla.annotate.plan import load_plan
    from onetwovla.data.annotation import save_cot

    root = Path(cfg.root)
    plan = load_plan(cfg.plan)
    model = load_object(cfg.vlm) if cfg.vlm else None
    if cfg.annotator == "gripper":
        annotator = GripperPauseAnnotator(reasoning_frames=cfg.reasoning_frames)
    elif cfg.annotator == "vlm":
        if model is None:
            raise ValueError("annotator=vlm needs vlm=module:callable")
        annotator = VLMIntervalAnnotator(model, cfg.num_frames, cfg.camera, cfg.reasoning_frames)
    else:
        raise ValueError(f"annotator={cfg.annotator!r}: use gripper or vlm")
    if cfg.captioner == "objects":
        captioner = ObjectRowCaptioner()
    elif cfg.captioner == "vlm":
        if model is None:
            raise ValueError("captioner=vlm needs vlm=module:callable")
        captioner = VLMCaptioner(model, cfg.camera, plan.instruction)
    elif cfg.captioner == "none":
        captioner = FixedCaptioner()
    else:
        raise ValueError(f"captioner={cfg.captioner!r}: use objects, vlm or none")
    needs_images = cfg.annotator == "vlm" or cfg.captioner == "vlm"
    reader = FolderReader(root, proprio_key=cfg.proprio_key, images=needs_images)
    with tqdm(total=len(reader.episodes), desc="annotate", unit="ep") as bar:
        anns = annotate_views(iter(reader), plan, annotator, captioner, progress=bar.update)
    out: dict = {"root": str(root), "episodes": len(anns)}
    if cfg.write:
        out["annotations"] = str(write_annotations(root, anns))
    cot = cfg.cot if cfg.cot is not None else str(root / "cot.json")
    if cot.lower() != "none":
        save_cot(cot, anns)
        out["cot"] = cot
    ivs = [iv for a in anns for iv in a.reasoning_intervals]
    kinds = {
        "total": len(ivs),
        "question": sum(iv.question is not None for iv in ivs),
        "failure": sum(
            bool(iv.updated and iv.updated.scene and plan.failure_note in iv.updated.scene) for iv in ivs
        ),
    }
    out["reasoning_intervals"] = kinds
    return out


ConfigStore.instance().store(name="annotate", node=AnnotateConfig)


@hydra.main(config_name="annotate", config_path=None, version_base=None)
def _main(cfg) -> None:
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    print(json.dumps(run(OmegaConf.to_object(cfg))))


def main() -> None:
    """Console entry point ``onetwovla-annotate``."""
    _main()


if __name__ == "__main__":
    main()
