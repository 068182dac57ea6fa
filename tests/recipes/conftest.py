import pytest
from recipe_helpers import collect_hotpot


@pytest.fixture(scope="session")
def hotpot_dataset(tmp_path_factory):
    """Two Hotpot expert episodes (one with the interaction) written by the collection code."""
    root = tmp_path_factory.mktemp("data") / "hotpot"
    collect_hotpot(root)
    return root
