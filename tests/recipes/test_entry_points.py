"""The installed console scripts find the packaged recipes (Hydra resolves them as a module)."""

import subprocess
import sys

import pytest


@pytest.mark.parametrize(
    "module,args",
    [
        ("onetwovla.cli.main_job", []),
        ("onetwovla.cli.train", ["task=grounding_single", "method=flat"]),
        ("onetwovla.cli.evaluate", ["task=cocktail", "method=dual_system"]),
    ],
)
def test_entry_point_composes_its_recipe(module, args, tmp_path):
    res = subprocess.run(
        [sys.executable, "-m", module, "--cfg", "job", *args], capture_output=True, text=True, timeout=120,
        cwd=tmp_path,  # away from the source tree: imports go through the installed package
    )
    assert res.returncode == 0, res.stderr[-2000:]
    assert "task:" in res.stdout and "id:" in res.stdout
