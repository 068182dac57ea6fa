"""Env contract: both checkers, spaces, errors, blow-up truncation, visibility masking."""

import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch

import onetwovla.envs
from onetwovla.data import keys
from onetwovla.envs.base import OBJECT_COLUMNS, OBJECT_DIM

TASKS = sorted(onetwovla.envs.TASKS)


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)


@pytest.mark.parametrize("task", TASKS)
def test_gymnasium_check_env(task):
    from gymnasium.utils.env_checker import check_env

    env = gym.make(onetwovla.envs.env_id(task))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the checker's warnings count as failures
        check_env(env.unwrapped, skip_render_check=True)
    env.close()


@pytest.mark.parametrize("task", TASKS)
def test_torchrl_check_env_specs(task):
    from torchrl.envs import GymEnv
    from torchrl.envs.utils import check_env_specs

    env = GymEnv(onetwovla.envs.env_id(task))
    check_env_specs(env)
    td = env.rollout(3)
    assert td["base_image"].shape == (3, 64, 64, 3) and td["base_image"].dtype == torch.uint8
    assert td["objects"].shape == (3, 12, OBJECT_DIM)
    assert td["proprio"].shape == (3, 7)
    assert isinstance(td[0]["instruction"], str) and td[0]["instruction"]


def test_observation_layout_and_text():
    env = gym.make("onetwovla/Hotpot-v0", image_size=32)
    obs, info = env.reset(seed=3)
    assert obs["base_image"].shape == (32, 32, 3) and obs["wrist_image"].shape == (32, 32, 3)
    assert OBJECT_COLUMNS[keys.OBJ_CATEGORY] == "category" and OBJECT_COLUMNS[keys.OBJ_VISIBLE] == "visible"
    rows = obs["objects"]
    visible = rows[:, keys.OBJ_VISIBLE] == 1.0
    assert visible.sum() >= 8  # plates, food, pot and strainer are on the table
    assert np.all(rows[~visible] == 0.0)
    assert np.all(rows[visible, keys.OBJ_CATEGORY] >= 1)
    assert obs["instruction"].startswith("Dip the beef and the ")
    assert obs["human_utterance"] == "" and int(obs["utterance_count"]) == 0
    space = env.observation_space["instruction"]
    assert space.contains("Sure! Would you like green bok choy, enoki mushrooms, or cabbage? 1, 2.")
    assert info["success"] is False and [e["type"] for e in info["events"]] == ["episode_start"]


def test_hidden_food_rows_are_zero():
    """What is in the strainer under the broth cannot be seen: its row is all zero."""
    env = gym.make("onetwovla/Hotpot-v0", render_cameras=False).unwrapped
    env.reset(seed=0)
    s = env.objects["strainer"]
    beef = env.objects["beef"]
    beef.pos = s.pos + np.array([0.0, 0.0, 0.003 + beef.half[2]])
    env.put_in("beef", "strainer")
    env._sync()
    row = env.object_rows()[env.row_keys.index("beef")]
    assert np.all(row == 0.0)
    s.pos = s.pos + np.array([0.0, 0.0, 0.2])  # lifted out of the pot: visible again
    env._follow()
    env._sync()
    row = env.object_rows()[env.row_keys.index("beef")]
    assert row[keys.OBJ_VISIBLE] == 1.0 and row[keys.OBJ_CATEGORY] > 0


def _visible_one_ray_at_a_time(env, o) -> bool:
    """Reference for the batched visibility test: one ``mj_ray`` per sample point, in order."""
    import mujoco

    if not o.active:
        return False
    cam = env.data.cam_xpos[env._base_cam].copy()
    cam_r = env.data.cam_xmat[env._base_cam].reshape(3, 3)
    tan_y = np.tan(np.deg2rad(env.model.cam_fovy[env._base_cam]) / 2.0)
    world = o.pos + env._vis_points(o) @ o.rot.T
    pc = (world - cam) @ cam_r
    depth = -pc[:, 2]
    inside = (depth > 1e-3) & (np.abs(pc[:, 0]) <= tan_y * depth) & (np.abs(pc[:, 1]) <= tan_y * depth)
    gid = np.zeros(1, np.int32)
    for w in world[inside]:
        mujoco.mj_ray(env.model, env.data, cam, w - cam, None, 1, -1, gid)
        if int(gid[0]) in o.geom_ids:
            return True
    return False


@pytest.mark.parametrize("task", TASKS)
def test_batched_visibility_matches_one_ray_at_a_time(task):
    """All rays in one ``mj_multiRay`` call decide visibility exactly as single rays do, including
    objects hidden by the arm, by containers or outside the frustum along an expert episode."""
    from onetwovla.envs.experts import make_expert

    env = gym.make(onetwovla.envs.env_id(task), render_cameras=False)
    obs, _ = env.reset(seed=3)
    expert = make_expert(env, seed=3)
    u = env.unwrapped
    seen = set()
    for t in range(120):
        obs, _, term, trunc, _ = env.step(expert.act(obs))
        if t % 3:
            continue
        want = np.array([_visible_one_ray_at_a_time(u, u.objects[k]) for k in u.row_keys])
        got = u.visible_mask()
        assert np.array_equal(got, want), f"{task} step {t}: {got} != {want}"
        assert np.array_equal(obs["objects"][: len(want), keys.OBJ_VISIBLE] == 1.0, want)
        seen.update(want.tolist())
        if term or trunc:
            break
    assert True in seen
    if not task.startswith("Grounding"):  # grounding scenes stay in view for the whole reach
        assert False in seen  # hidden rows occurred too


@pytest.mark.parametrize(
    "action, match",
    [
        (np.full(7, np.nan, np.float32), "non-finite"),
        (np.array([0, 0, 0, 0, 0, 0, np.inf], np.float32), "non-finite"),
        (np.zeros(6, np.float32), r"shape \(6,\)"),
        (np.zeros((1, 7), np.float32), r"shape \(1, 7\)"),
        ("open", "numeric"),
    ],
)
def test_bad_actions_raise_clear_errors(action, match):
    env = gym.make("onetwovla/GroundingSingle-v0", render_cameras=False)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.step(action)


@pytest.mark.parametrize("field, value", [("qvel", 1e12), ("qpos", np.nan)])
def test_physics_blow_up_truncates_instead_of_crashing(tmp_path, monkeypatch, field, value):
    monkeypatch.chdir(tmp_path)  # MuJoCo appends its warning to ./MUJOCO_LOG.TXT
    env = gym.make("onetwovla/GroundingSingle-v0", render_cameras=False)
    env.reset(seed=0)
    getattr(env.unwrapped.data, field)[:] = value  # NaN or beyond MuJoCo's bad-value threshold
    obs, reward, terminated, truncated, info = env.step(np.zeros(7, np.float32))
    assert truncated and not terminated
    assert "physics_unstable" in info["truncation_reason"]
    assert np.all(np.isfinite(obs["proprio"]))
    assert any(e["type"] == "physics_unstable" for e in info["events"])
    env.reset(seed=1)  # still usable
    _, _, _, truncated, _ = env.step(np.zeros(7, np.float32))
    assert not truncated


def test_env_pickles_without_its_renderer():
    env = gym.make("onetwovla/GroundingSingle-v0").unwrapped
    env.reset(seed=0)
    env.step(np.zeros(7, np.float32))  # creates the renderer
    clone = pickle.loads(pickle.dumps(env))
    assert clone._renderer is None
    obs, _ = clone.reset(seed=0)
    ref, _ = env.reset(seed=0)
    np.testing.assert_array_equal(obs["base_image"], ref["base_image"])
    np.testing.assert_array_equal(obs["objects"], ref["objects"])


def test_reset_is_deterministic_and_layouts_vary():
    env = gym.make("onetwovla/Cocktail-v0", render_cameras=False)
    a, _ = env.reset(seed=5)
    b, _ = env.reset(seed=5)
    c, _ = env.reset(seed=6)
    np.testing.assert_array_equal(a["objects"], b["objects"])
    assert not np.array_equal(a["objects"], c["objects"])


def test_bad_constructor_arguments():
    with pytest.raises(ValueError, match="misalign_prob"):
        gym.make("onetwovla/Hotpot-v0", misalign_prob=2.0)
    with pytest.raises(ValueError, match="food_miss_prob"):
        gym.make("onetwovla/Hotpot-v0", food_miss_prob=-0.1)
    with pytest.raises(ValueError, match="food_offset"):
        gym.make("onetwovla/Hotpot-v0", food_offset=0.05)
    with pytest.raises(ValueError, match="strainer_offset"):
        gym.make("onetwovla/Hotpot-v0", strainer_offset=-0.01)
    with pytest.raises(ValueError, match="retry_step"):
        gym.make("onetwovla/Hotpot-v0", retry_step="again")
    with pytest.raises(ValueError, match="TomatoEgg: miss_prob"):
        gym.make("onetwovla/TomatoEgg-v0", miss_prob=1.5)
    with pytest.raises(ValueError, match="TomatoEgg: bottle_spread"):
        gym.make("onetwovla/TomatoEgg-v0", bottle_spread=0.05)
    for place in ((0.0, 0.05), (-0.15, -0.05), (-0.15,)):
        with pytest.raises(ValueError, match="TomatoEgg: oil_place"):
            gym.make("onetwovla/TomatoEgg-v0", oil_place=place)
    with pytest.raises(ValueError, match="recipe"):
        gym.make("onetwovla/Cocktail-v0", recipe="Martini")
    with pytest.raises(ValueError, match="num_objects"):
        gym.make("onetwovla/Cocktail-v0", num_objects=4)
    with pytest.raises(ValueError, match="pours=5"):
        gym.make("onetwovla/Cocktail-v0", pours=5)
    with pytest.raises(ValueError, match="pours >= 3"):
        gym.make("onetwovla/Cocktail-v0", pours=2, interruption=True)
    with pytest.raises(ValueError, match="unknown split"):
        gym.make("onetwovla/GroundingOpenWorld-v0", splits=("nowhere",))


def test_cocktail_pours_cuts_the_recipes_and_the_shelf():
    from onetwovla.envs.tasks.cocktail import BOTTLES, RECIPES

    env = gym.make("onetwovla/Cocktail-v0", render_cameras=False, pours=2).unwrapped
    assert {k: len(v) for k, v in env.recipes.items()} == {k: 2 for k in RECIPES}
    assert all(v == RECIPES[k][:2] for k, v in env.recipes.items())
    used = {b for v in env.recipes.values() for b in v}
    assert set(env.bottles) == used and len(env.bottles) < len(BOTTLES)
    seen = set()
    for seed in range(12):
        obs, _ = env.reset(seed=seed)
        assert env.ingredients == list(env.recipes[env.recipe_name])
        assert int(obs["objects"][:, 1].sum()) == len(env.bottles) + 1  # the bottles and the glass
        assert all(b in env.scene() for b in env.ingredients)  # the scene places what the recipe needs
        seen.add(env.recipe_name)
    assert seen == set(RECIPES)
    full = gym.make("onetwovla/Cocktail-v0", render_cameras=False).unwrapped
    assert full.bottles == BOTTLES and full.recipes == RECIPES
    with_lemon = gym.make("onetwovla/Cocktail-v0", render_cameras=False, pours=3, interruption=True).unwrapped
    assert "lemon-flavored vodka" in with_lemon.bottles


def test_speech_between_steps_is_reported_in_the_next_steps_info_once():
    env = gym.make("onetwovla/Hotpot-v0", render_cameras=False, interaction=True)
    env.reset(seed=0)
    env.step(np.zeros(7, np.float32))
    env.unwrapped.say("Which vegetable would you like?")
    _, _, _, _, info = env.step(np.zeros(7, np.float32))
    said = [e for e in info["events"] if e["type"] == "robot_said"]
    assert [e["text"] for e in said] == ["Which vegetable would you like?"]
    _, _, _, _, info = env.step(np.zeros(7, np.float32))
    assert not [e for e in info["events"] if e["type"] == "robot_said"]
