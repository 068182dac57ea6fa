from onetwovla.envs.catalogue import (
    CATALOGUE,
    NUM_CATEGORIES,
    OPEN_WORLD_TEST_OBJECTS,
    SINGLE_ENV_OBJECTS,
    SPLITS,
    by_id,
    by_name,
    grounding_objects,
)


def test_ids_are_positions_plus_one_and_unique():
    assert [e.category_id for e in CATALOGUE] == list(range(1, len(CATALOGUE) + 1))
    assert len({e.name for e in CATALOGUE}) == len(CATALOGUE)
    assert NUM_CATEGORIES == len(CATALOGUE) + 1
    assert by_id(by_name("eggplant").category_id).name == "eggplant"


def test_paper_objects_and_splits():
    grounding = {e.name for e in grounding_objects()}
    assert len(grounding) >= 20
    for name in (*SINGLE_ENV_OBJECTS, *OPEN_WORLD_TEST_OBJECTS):
        assert name in grounding
    counts = {s: sum(by_name(n).split == s for n in OPEN_WORLD_TEST_OBJECTS) for s in SPLITS}
    assert counts == {"seen_robot": 5, "seen_vl_only": 10, "unseen": 5}


def test_grounding_objects_have_words_and_fit_the_gripper():
    for e in grounding_objects():
        assert e.attributes and e.facts, e.name
        assert min(e.size) > 0


def test_unknown_names_and_splits_fail_clearly():
    import pytest

    with pytest.raises(KeyError, match="no catalogue entry"):
        by_name("unicorn")
    with pytest.raises(ValueError, match="unknown split"):
        grounding_objects(("nowhere",))
