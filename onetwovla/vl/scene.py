"""Random tabletop layouts from the object catalogue, rendered with MuJoCo from robot-like viewpoints.

The paper's synthetic pipeline asks a language model for tabletop layout descriptions and renders
them with a text-to-image model (Sec. 3.3). Here the layouts are drawn from the catalogue
(``onetwovla.envs.catalogue``) and rendered by the same simulator the tasks use, so a
vision-language sample has exactly the observation modes of robot data: the base and wrist images
and the object-centric rows (``onetwovla.envs.base.OBJECT_COLUMNS``, first rows = objects on the
table in random order, the rest zero, hidden objects zeroed), as the Open-World grounding task lays
them out.

Viewpoints: the base camera is the robots' (jittered a few centimetres and degrees per layout), the
wrist camera looks from a random gripper pose above the table; table and floor colours vary like
the Open-World environments.

>>> import numpy as np
>>> scene = VLScene(image_size=32)
>>> layout = scene.sample_layout(np.random.default_rng(0))
>>> obs = scene.render(layout)
>>> obs["base_image"].shape, obs["objects"].shape[1] == scene.object_dim
((32, 32, 3), True)
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from onetwovla.envs import geometry as geo
from onetwovla.envs.base import DEFAULT_NUM_OBJECTS, OBJECT_DIM, ObjectSpec, TabletopEnv
from onetwovla.envs.catalogue import by_name, grounding_objects
from onetwovla.envs.tasks.grounding import FLOOR_COLOURS, TABLE_COLOURS, key_of

VL_SPLITS = ("seen_robot", "seen_vl_only")
"""Catalogue splits the synthetic data draws from: never ``unseen`` (paper Sec. 4.4)."""

X_RANGE = (-0.08, 0.24)
Y_RANGE = (-0.26, 0.26)


@dataclass(frozen=True)
class Layout:
    """One tabletop: object names (row order), their positions (x, y, z) and yaws, colours, views."""

    names: tuple[str, ...]
    positions: tuple[tuple[float, float, float], ...]
    yaws: tuple[float, ...]
    table_rgb: tuple[float, float, float]
    floor_rgb: tuple[float, float, float]
    camera_offset: tuple[float, float, float]
    camera_tilt: float
    ee_pos: tuple[float, float, float]
    ee_yaw: float

    def position_of(self, name: str) -> np.ndarray:
        return np.asarray(self.positions[self.names.index(name)])

    def position_map(self) -> dict[str, np.ndarray]:
        return {n: np.asarray(p) for n, p in zip(self.names, self.positions)}


class _SceneEnv(TabletopEnv):
    """A tabletop holding every object of ``pool``; layouts are set from outside (no task logic)."""

    task_id = "VLScene"

    def __init__(self, pool: tuple[str, ...], **kwargs):
        self.pool = tuple(pool)
        super().__init__(**kwargs)

    def object_specs(self) -> list[ObjectSpec]:
        # rows are chosen per layout (``row_keys``), so no object owns a fixed row
        return [
            ObjectSpec(key_of(n), n, grasp_width=min(2 * by_name(n).size[1], 0.07), row=False)
            for n in self.pool
        ]

    def reset_task(self, rng, options) -> None:
        self.instruction = "Describe the table."


class VLScene:
    """Samples and renders synthetic tabletop layouts (see the module docstring).

    Args:
        image_size: square image side (64 as the robot data by default).
        num_objects: object rows per sample (must match the robot data, 12 in the tasks).
        splits: catalogue splits the objects come from.
        objects_per_scene: inclusive range of objects on the table.
        camera_jitter: base-camera position jitter in metres (and ``camera_jitter`` rad of tilt).
    """

    def __init__(
        self,
        image_size: int = 64,
        num_objects: int = DEFAULT_NUM_OBJECTS,
        splits: tuple[str, ...] = VL_SPLITS,
        objects_per_scene: tuple[int, int] = (3, 6),
        camera_jitter: float = 0.02,
        min_distance: float = 0.10,
    ):
        lo, hi = objects_per_scene
        if not 2 <= lo <= hi:
            raise ValueError(f"VLScene: objects_per_scene={objects_per_scene} must satisfy 2 <= low <= high")
        if hi > num_objects:
            raise ValueError(f"VLScene: up to {hi} objects per scene but only num_objects={num_objects} rows")
        self.pool = tuple(e.name for e in grounding_objects(tuple(splits)))
        if len(self.pool) < hi:
            raise ValueError(f"VLScene: splits {splits} hold {len(self.pool)} objects, fewer than {hi}")
        self.splits = tuple(splits)
        self.objects_per_scene = (int(lo), int(hi))
        self.camera_jitter = float(camera_jitter)
        self.min_distance = float(min_distance)
        self.env = _SceneEnv(self.pool, image_size=image_size, num_objects=num_objects)
        self.env.reset(seed=0)
        m = self.env.model
        self._cam = m.camera("base").id
        self._cam_pos = m.cam_pos[self._cam].copy()
        self._cam_quat = m.cam_quat[self._cam].copy()
        self._table = m.geom("table").id
        self._floor = m.geom("floor").id

    @property
    def image_size(self) -> int:
        return self.env.image_size

    @property
    def num_objects(self) -> int:
        return self.env.num_objects

    @property
    def object_dim(self) -> int:
        return OBJECT_DIM

    def sample_layout(self, rng: np.random.Generator) -> Layout:
        lo, hi = self.objects_per_scene
        n = int(rng.integers(lo, hi + 1))
        names = [self.pool[i] for i in rng.permutation(len(self.pool))[:n]]
        placed: list[np.ndarray] = []
        for _ in names:
            for _try in range(300):
                p = np.array([rng.uniform(*X_RANGE), rng.uniform(*Y_RANGE)])
                if all(np.linalg.norm(p - q) > self.min_distance for q in placed):
                    break
            placed.append(p)
        positions = tuple(
            (float(p[0]), float(p[1]), float(by_name(nm).size[2])) for p, nm in zip(placed, names)
        )
        j = self.camera_jitter
        return Layout(
            names=tuple(names),
            positions=positions,
            yaws=tuple(float(rng.uniform(-0.4, 0.4)) for _ in names),
            table_rgb=TABLE_COLOURS[int(rng.integers(len(TABLE_COLOURS)))],
            floor_rgb=FLOOR_COLOURS[int(rng.integers(len(FLOOR_COLOURS)))],
            camera_offset=tuple(float(x) for x in rng.uniform(-j, j, 3)),
            camera_tilt=float(rng.uniform(-j, j)),
            ee_pos=(
                float(rng.uniform(-0.08, 0.2)),
                float(rng.uniform(-0.2, 0.2)),
                float(rng.uniform(0.14, 0.32)),
            ),
            ee_yaw=float(rng.uniform(-0.5, 0.5)),
        )

    def render(self, layout: Layout) -> dict[str, np.ndarray]:
        """``base_image`` / ``wrist_image`` (H, W, 3) uint8 and ``objects`` (K, D_obj) float32."""
        env = self.env
        for key in env.objects:
            env.park(key)
        for name, pos, yaw in zip(layout.names, layout.positions, layout.yaws):
            env.place(key_of(name), pos, yaw=yaw)
        env.row_keys = [key_of(n) for n in layout.names]
        m = env.model
        m.geom_rgba[self._table, :3] = layout.table_rgb
        m.geom_rgba[self._floor, :3] = layout.floor_rgb
        m.cam_pos[self._cam] = self._cam_pos + np.asarray(layout.camera_offset)
        tilt = geo.mat_to_quat(geo.rot_x(layout.camera_tilt))
        q = np.zeros(4)
        mujoco.mju_mulQuat(q, self._cam_quat, tilt)
        m.cam_quat[self._cam] = q
        env.ee_pos = np.asarray(layout.ee_pos, dtype=np.float64)
        env.ee_rot = geo.yaw_mat(layout.ee_yaw)
        env._sync()
        obs = env._obs()  # the tasks' own observation code: same images and rows as robot data
        return {k: obs[k] for k in ("base_image", "wrist_image", "objects")}

    def close(self) -> None:
        self.env.close()
