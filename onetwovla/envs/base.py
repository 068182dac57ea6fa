"""Tabletop simulation shared by every task: a free-floating parallel-jaw gripper over a table.

The paper's robot is a Franka arm with a parallel-jaw gripper driven by end-effector actions
(Sec. 4, appendix "Hardware Setup"). Here the gripper is a MuJoCo mocap body whose pose follows the
7-D action ``[dpos(3), drot axis-angle(3), gripper width target(1)]`` at 20 Hz; the two fingers are
slide joints under position actuators, the only simulated dynamics. Manipulation is kinematic so a
small policy can learn it on a CPU: closing the fingers on an object within reach of its grasp
point attaches it to the gripper; opening releases it and it settles on the support below (table,
plate, shelf, strainer, ...). "Pouring" is tilting a held bottle over a container for a few steps.

Observations (the package's env contract):

* ``base_image`` / ``wrist_image``: uint8 (H, W, 3), shadows off (a 64 px frame costs ~0.3 ms);
* ``objects``: float32 (K, D_obj), one fixed row per task object, laid out as ``OBJECT_COLUMNS``;
  a row is all zero where the base camera cannot see the object. Visibility is decided by geometry:
  rays from the base camera to five points of the object (centre and four upper corners) inside the
  camera frustum; the object is visible when at least one ray's first hit is the object itself;
* ``proprio``: float32 (7,) ``[ee pos(3), ee rotation vector(3), finger opening(1)]``;
* ``instruction`` and ``human_utterance``: text; ``utterance_count``: how many times the human spoke.

``info`` holds ``success``, ``events`` (this step's subtask / failure / interaction events as
dicts), ``plan`` progress and, on a physics blow-up, ``truncation_reason``.
"""

from __future__ import annotations

import logging
import os
import string
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from onetwovla.envs import geometry as geo
from onetwovla.envs.catalogue import SHAPES, CatalogueEntry, by_name

log = logging.getLogger(__name__)

FPS = 20
CONTROL_DT = 1.0 / FPS
TABLE_TOP = 0.0
MAX_WIDTH = 0.08
MAX_DPOS = 0.04  # m per control step (0.8 m/s)
MAX_DROT = 0.4  # rad per control step
WORKSPACE_LOW = np.array([-0.40, -0.50, TABLE_TOP + 0.004])
WORKSPACE_HIGH = np.array([0.55, 0.50, 0.60])
HOME_POS = np.array([-0.05, 0.0, 0.30])
LIFT_HOLD = 3
"""Frames an object must stay held above its task's lift height before the lift counts
(:meth:`TabletopEnv.lift_held`). A lift counted at the crossing itself ends the demonstrations
with the robot stopped just past the height, so a policy that imitates them stops a millimetre
short about as often as just past it."""
TEXT_CHARSET = string.ascii_letters + string.digits + string.punctuation + " "
MAX_TEXT = 512

# object-row layout (columns 0 and 1 fixed by onetwovla.data.keys)
OBJECT_COLUMNS: tuple[str, ...] = (
    "category",
    "visible",
    "x",
    "y",
    "z",
    "yaw_sin",
    "yaw_cos",
    "tilt",
    "r",
    "g",
    "b",
    "size_x",
    "size_y",
    "size_z",
    *(f"shape_{s}" for s in SHAPES),
    "held",
    "grasp_dx",
    "grasp_dy",
    "grasp_dz",
)
OBJECT_DIM = len(OBJECT_COLUMNS)
_COL = {name: i for i, name in enumerate(OBJECT_COLUMNS)}
DEFAULT_NUM_OBJECTS = 12
PROPRIO_DIM = 7
HIDDEN_GROUP = 5  # geom group of objects taken out of the scene (not rendered)

_PHYSICS_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADQACC,
    mujoco.mjtWarning.mjWARN_BADCTRL,
)


@dataclass(frozen=True)
class ObjectSpec:
    """A task object: its catalogue entry, optional custom geoms and grasp geometry (body frame)."""

    key: str
    entry: str
    geoms: tuple[str, ...] = ()
    rgb: tuple[float, float, float] | None = None
    grasp_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    grasp_width: float | None = None
    vis_points: tuple[tuple[float, float, float], ...] | None = None
    graspable: bool = True
    row: bool = True


@dataclass
class SceneObject:
    """Run-time state of one task object (poses live here; MuJoCo only draws them)."""

    spec: ObjectSpec
    entry: CatalogueEntry
    body_id: int
    mocap_id: int
    geom_ids: frozenset[int]
    pos: np.ndarray = field(default_factory=lambda: np.zeros(3))
    rot: np.ndarray = field(default_factory=lambda: np.eye(3))
    active: bool = True
    held: bool = False
    container: str | None = None
    rel: np.ndarray = field(default_factory=lambda: np.zeros(3))
    support: str = "table"

    @property
    def key(self) -> str:
        return self.spec.key

    @property
    def half(self) -> np.ndarray:
        return np.asarray(self.entry.size)

    def grasp_point(self) -> np.ndarray:
        return self.pos + self.rot @ np.asarray(self.spec.grasp_offset)

    def top(self) -> np.ndarray:
        return self.pos + self.rot @ np.array([0.0, 0.0, self.half[2]])

    @property
    def grasp_width(self) -> float:
        return self.spec.grasp_width if self.spec.grasp_width is not None else 2.0 * float(self.half[1])


def primitive_geom(shape: str, size, rgb, pos=(0.0, 0.0, 0.0), euler=None) -> str:
    hx, hy, hz = size
    if shape == "box":
        s = f"{hx} {hy} {hz}"
    elif shape == "cylinder":
        s = f"{max(hx, hy)} {hz}"
    elif shape == "sphere":
        s = f"{max(hx, hy, hz)}"
    elif shape == "capsule":
        r = max(hx, hy)
        s = f"{r} {max(hz - r, 1e-3)}"
    else:
        s = f"{hx} {hy} {hz}"
    e = "" if euler is None else f' euler="{euler[0]} {euler[1]} {euler[2]}"'
    p = f"{pos[0]} {pos[1]} {pos[2]}"
    return f'<geom type="{shape}" size="{s}" pos="{p}"{e} rgba="{rgb[0]} {rgb[1]} {rgb[2]} 1"/>'


class CameraPairRenderer:
    """Renders several fixed cameras side by side into one offscreen buffer and reads it back once
    (one GPU-CPU synchronisation per step instead of one per camera). Holds a GL context: never
    pickled, created lazily by the env.

    Where OpenGL is Mesa's software rasteriser (llvmpipe, a machine without a GPU), its worker
    threads cost more than they save on 64x64 frames: unless ``LP_NUM_THREADS`` is set, the first
    renderer of a process asks for rasterising in the calling thread (0.70 instead of 0.90 ms for
    the two cameras on a 2-core machine). Drivers of real GPUs ignore the variable."""

    def __init__(self, model: mujoco.MjModel, size: int, cameras: tuple[str, ...]):
        os.environ.setdefault("LP_NUM_THREADS", "0")
        from mujoco import gl_context

        self.size = int(size)
        self.model = model
        self._gl = gl_context.GLContext(self.size * len(cameras), self.size)
        self._gl.make_current()
        self._ctx = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150.value)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._ctx)
        self._scene = mujoco.MjvScene(model=model, maxgeom=2000)
        self._opt = mujoco.MjvOption()
        self._opt.geomgroup[HIDDEN_GROUP] = 0
        self._cams = []
        for name in cameras:
            cam = mujoco.MjvCamera()
            cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
            cam.fixedcamid = model.camera(name).id
            self._cams.append(cam)
        self._rects = [mujoco.MjrRect(i * self.size, 0, self.size, self.size) for i in range(len(cameras))]
        self._full = mujoco.MjrRect(0, 0, self.size * len(cameras), self.size)
        self._buf = np.zeros((self.size, self.size * len(cameras), 3), np.uint8)

    def render(self, data: mujoco.MjData) -> list[np.ndarray]:
        self._gl.make_current()
        for cam, rect in zip(self._cams, self._rects):
            mujoco.mjv_updateScene(
                self.model, data, self._opt, None, cam, mujoco.mjtCatBit.mjCAT_ALL.value, self._scene
            )
            mujoco.mjr_render(rect, self._scene, self._ctx)
        mujoco.mjr_readPixels(self._buf, None, self._full, self._ctx)
        img = self._buf[::-1]
        return [img[:, i * self.size : (i + 1) * self.size].copy() for i in range(len(self._cams))]

    def close(self) -> None:
        if self._gl is not None:
            self._ctx.free()
            self._gl.free()
            self._gl = None


class TabletopEnv(gym.Env):
    """Base class of the simulated tasks (see the module docstring for the spaces).

    Subclasses define ``task_id``, ``object_specs()``, ``static_xml()``, ``reset_task()``,
    ``update_task()`` and optionally ``support_at()``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": FPS}
    task_id = "Tabletop"
    default_max_steps = 400
    n_substeps = 5

    def __init__(
        self,
        image_size: int = 64,
        num_objects: int = DEFAULT_NUM_OBJECTS,
        render_mode: str | None = None,
        render_cameras: bool = True,
        terminate_after_success: int = 4,
    ):
        super().__init__()
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode {render_mode!r} not in {self.metadata['render_modes']}")
        self.image_size = int(image_size)
        self.render_mode = render_mode
        self.render_cameras = bool(render_cameras)
        self.terminate_after_success = int(terminate_after_success)
        specs = self.object_specs()
        n_rows = sum(1 for s in specs if s.row)
        if num_objects < n_rows:
            raise ValueError(f"{self.task_id}: num_objects={num_objects} < the task's {n_rows} object rows")
        self.num_objects = int(num_objects)
        self.model = mujoco.MjModel.from_xml_string(self._build_xml(specs))
        self.data = mujoco.MjData(self.model)
        self._renderer: mujoco.Renderer | None = None
        self._ee_mocap = self.model.body_mocapid[self.model.body("ee").id]
        self._finger_qadr = [self.model.jnt_qposadr[self.model.joint(n).id] for n in ("finger_l", "finger_r")]
        self._base_cam = self.model.camera("base").id
        self._row_templates: dict[tuple[str, int], np.ndarray] = {}
        self._vis_cache: tuple | None = None
        self._quat = np.zeros(4)
        self.objects: dict[str, SceneObject] = {}
        for s in specs:
            body = self.model.body(f"obj_{s.key}")
            geoms = frozenset(int(g) for g in np.nonzero(self.model.geom_bodyid == body.id)[0])
            self.objects[s.key] = SceneObject(
                spec=s,
                entry=by_name(s.entry),
                body_id=body.id,
                mocap_id=int(self.model.body_mocapid[body.id]),
                geom_ids=geoms,
            )
        self.row_keys = [s.key for s in specs if s.row]

        img = gym.spaces.Box(0, 255, (self.image_size, self.image_size, 3), np.uint8)
        self.observation_space = gym.spaces.Dict(
            {
                "base_image": img,
                "wrist_image": img,
                "objects": gym.spaces.Box(-100.0, 100.0, (self.num_objects, OBJECT_DIM), np.float32),
                "proprio": gym.spaces.Box(-10.0, 10.0, (PROPRIO_DIM,), np.float32),
                "instruction": gym.spaces.Text(MAX_TEXT, min_length=0, charset=TEXT_CHARSET),
                "human_utterance": gym.spaces.Text(MAX_TEXT, min_length=0, charset=TEXT_CHARSET),
                "utterance_count": gym.spaces.Box(0, 1_000_000, (), np.int64),
            }
        )
        low = np.array([-MAX_DPOS] * 3 + [-MAX_DROT] * 3 + [0.0], np.float32)
        self.action_space = gym.spaces.Box(
            low, -low + np.array([0] * 6 + [MAX_WIDTH], np.float32), dtype=np.float32
        )

        self.ee_pos = HOME_POS.copy()
        self.ee_rot = np.eye(3)
        self.width_target = MAX_WIDTH
        self.held: SceneObject | None = None
        self.instruction = ""
        self.human_utterance = ""
        self.utterance_count = 0
        self.robot_speech: list[tuple[int, str]] = []
        self.events: list[dict] = []
        self.event_log: list[dict] = []
        self.frame = 0
        self.success = False
        self._success_steps = 0
        self._up_since: int | None = None
        self.human = None
        self.plan: list[str] = []
        self.done_steps: list[str] = []
        self.reasoning_points: list[dict] = []

    # ------------------------------------------------------------------ scene construction
    def object_specs(self) -> list[ObjectSpec]:
        raise NotImplementedError

    def static_xml(self) -> str:
        """Extra static world geoms (shelf, rack, ...)."""
        return ""

    def _object_body_xml(self, s: ObjectSpec) -> str:
        e = by_name(s.entry)
        rgb = s.rgb or e.rgb
        geoms = s.geoms or (primitive_geom(e.shape, e.size, rgb),)
        return f'<body name="obj_{s.key}" mocap="true" pos="0 0 -1">{"".join(geoms)}</body>'

    def _build_xml(self, specs: list[ObjectSpec]) -> str:
        n = max(self.image_size, 64)
        a = 0.75  # wrist camera pitch (rad): looks down and forward at the fingertips
        return f"""
<mujoco model="onetwovla_{self.task_id}">
  <compiler angle="radian"/>
  <option timestep="{CONTROL_DT / self.n_substeps}" integrator="implicitfast" gravity="0 0 0">
    <flag contact="disable"/>
  </option>
  <visual>
    <quality shadowsize="0" offsamples="0" numslices="10" numstacks="5" numquads="1"/>
    <global offwidth="{2 * n}" offheight="{n}"/>
    <headlight ambient="0.45 0.45 0.45" diffuse="0.5 0.5 0.5" specular="0 0 0"/>
  </visual>
  <default><geom contype="0" conaffinity="0"/></default>
  <worldbody>
    <geom name="floor" type="plane" size="2 2 0.1" pos="0 0 -0.75" rgba="0.35 0.33 0.32 1"/>
    <geom name="table" type="box" size="0.5 0.6 0.02" pos="0.1 0 {TABLE_TOP - 0.02}" rgba="0.62 0.48 0.34 1"/>
    <camera name="base" pos="-0.42 0 0.78" xyaxes="0 -1 0 0.82 0 0.57" fovy="50"/>
    {self.static_xml()}
    <body name="ee" mocap="true" pos="{HOME_POS[0]} {HOME_POS[1]} {HOME_POS[2]}">
      <geom type="box" size="0.018 0.05 0.012" pos="0 0 0.062" rgba="0.18 0.18 0.2 1"/>
      <geom type="cylinder" size="0.02 0.04" pos="0 0 0.115" rgba="0.3 0.3 0.33 1"/>
      <camera name="wrist" pos="-0.065 0 0.05" xyaxes="0 -1 0 {np.cos(a):.4f} 0 {np.sin(a):.4f}" fovy="80"/>
      <body name="finger_l" pos="0 0 0.02">
        <joint name="finger_l" type="slide" axis="0 1 0" range="0 {MAX_WIDTH / 2}"/>
        <geom type="box" size="0.009 0.005 0.032" pos="0 0.005 0" rgba="0.55 0.55 0.6 1" mass="0.02"/>
      </body>
      <body name="finger_r" pos="0 0 0.02">
        <joint name="finger_r" type="slide" axis="0 -1 0" range="0 {MAX_WIDTH / 2}"/>
        <geom type="box" size="0.009 0.005 0.032" pos="0 -0.005 0" rgba="0.55 0.55 0.6 1" mass="0.02"/>
      </body>
    </body>
    {"".join(self._object_body_xml(s) for s in specs)}
  </worldbody>
  <actuator>
    <position joint="finger_l" kp="40" dampratio="1" ctrlrange="0 {MAX_WIDTH / 2}"/>
    <position joint="finger_r" kp="40" dampratio="1" ctrlrange="0 {MAX_WIDTH / 2}"/>
  </actuator>
</mujoco>"""

    # ------------------------------------------------------------------ task hooks
    def reset_task(self, rng: np.random.Generator, options: dict | None) -> None:
        raise NotImplementedError

    def update_task(self) -> None:
        """Called after every control step: detect subtask completions, failures, success."""

    def support_at(self, obj: SceneObject, xy: np.ndarray) -> tuple[float, str]:
        """Height of the surface below ``xy`` where ``obj`` settles, and its name."""
        return TABLE_TOP, "table"

    def task_info(self) -> dict:
        return {}

    # ------------------------------------------------------------------ helpers for tasks
    def emit(self, event_type: str, **fields: Any) -> None:
        """Record a simulator event (it appears in ``info['events']`` of this step)."""
        ev = {"type": event_type, "frame": self.frame, **fields}
        self.events.append(ev)
        self.event_log.append(ev)

    def mark_reasoning(self, kind: str, content, **extra: Any) -> None:
        """Record a reasoning point at the current frame (read by ``onetwovla.envs.annotate``).

        ``kind`` is ``start``, ``subtask``, ``failure``, ``question`` (the human asked for something
        the robot must clarify), ``answer`` or ``intervention``; ``content`` is the reasoning R_hat
        the simulator state supports at this frame.
        """
        self.reasoning_points.append({"frame": self.frame, "kind": kind, "content": content, **extra})

    def slide_before_grasp(
        self, pending: set[str], key_of, slide: float, event: str, near: float = 0.05
    ) -> None:
        """Injected missed grasps. Each object named in ``pending`` (``key_of(name)`` is its key)
        whose grasp point the gripper comes within ``near`` m of slides ``slide`` m in a random
        direction across its support, so the close that follows lands beside it. It then leaves
        ``pending``, and ``event`` is emitted with its name (``what``) and the shift."""
        for name in sorted(pending):
            o = self.objects[key_of(name)]
            if np.linalg.norm(self.ee_pos - o.grasp_point()) >= near:
                continue
            pending.discard(name)
            a = self.np_random.uniform(0, 2 * np.pi)
            d = np.array([np.cos(a), np.sin(a)]) * slide
            o.pos = o.pos + np.r_[d, 0.0]
            self.emit(event, what=name, shift=d.round(4).tolist())

    def missed_grasps(
        self, pending: set[str], waiting, key_of, slide: float, across: float = 0.07, height: float = 0.04
    ) -> list[tuple[float, str]]:
        """One frame of a task's missed grasps, called from ``update_task`` on every frame. With
        nothing held: the injected misses of ``pending`` slide away (:meth:`slide_before_grasp`,
        event ``bottle_slid``), and the objects named in ``waiting`` (``key_of(name)`` is its key)
        whose grasp width the fingers closed past since the last frame (4 mm of slack), with the
        tool point within ``across`` m sideways and ``height`` m in height of their grasp point, are
        returned as ``(distance across, name)`` in the order given: the task's detected misses."""
        width, last = self.finger_width(), self._width_before
        self._width_before = width
        if self.held is not None:
            return []
        self.slide_before_grasp(pending, key_of, slide, "bottle_slid")
        if last is None:
            return []
        out = []
        for name in waiting:
            o = self.objects[key_of(name)]
            if not last > o.grasp_width - 0.004 >= width:
                continue
            d = o.grasp_point() - self.ee_pos
            if np.hypot(d[0], d[1]) < across and abs(d[2]) < height:
                out.append((float(np.hypot(d[0], d[1])), name))
        return out

    def lift_held(self, up: bool, frames: int = LIFT_HOLD) -> bool:
        """Whether ``up`` (an object held above the task's lift height) has held on every frame
        of the last ``frames``. A task calls it on every frame from ``update_task``, ``False``
        included, and counts its lift once it returns True."""
        if not up:
            self._up_since = None
            return False
        if self._up_since is None:
            self._up_since = self.frame
        return self.frame - self._up_since >= frames

    def complete_step(self, step: str) -> None:
        """Mark plan step ``step`` done and emit a ``subtask_done`` event."""
        self.done_steps.append(step)
        self.emit("subtask_done", step=step, index=len(self.done_steps) - 1)

    def place(self, key: str, pos, yaw: float = 0.0, support: str = "table") -> None:
        o = self.objects[key]
        o.pos = np.asarray(pos, dtype=np.float64).copy()
        o.rot = geo.yaw_mat(yaw)
        o.active, o.held, o.container, o.support = True, False, None, support
        self.model.geom_group[list(o.geom_ids)] = 0

    def park(self, key: str) -> None:
        """Take an object out of the scene (under the table, row zero)."""
        o = self.objects[key]
        o.active, o.held, o.container = False, False, None
        o.pos = np.array([0.0, 0.0, -1.0])
        self.model.geom_group[list(o.geom_ids)] = HIDDEN_GROUP  # not drawn
        if self.held is o:
            self.held = None

    def put_in(self, key: str, container: str) -> None:
        """Make ``key`` move with ``container`` (e.g. an ingredient in the strainer)."""
        o, c = self.objects[key], self.objects[container]
        o.container = container
        o.rel = o.pos - c.pos

    def release(self, reason: str = "opened") -> SceneObject | None:
        """Detach the held object and let it settle on the support below it."""
        o = self.held
        if o is None:
            return None
        self.held, o.held = None, False
        z, support = self.support_at(o, o.pos[:2])
        o.rot = geo.yaw_mat(geo.yaw_of(o.rot))
        o.pos = np.array([o.pos[0], o.pos[1], z + o.half[2]])
        o.support = support
        self.emit("released", object=o.key, support=support, reason=reason)
        self.on_released(o)
        return o

    def on_released(self, obj: SceneObject) -> None:
        """Task hook after an object settled (e.g. an ingredient dropped into the strainer)."""

    def finger_width(self) -> float:
        return float(sum(self.data.qpos[a] for a in self._finger_qadr))

    # ------------------------------------------------------------------ gym API
    def say(self, text: str) -> None:
        """The robot speaks (its question to the human); the simulated human hears it."""
        text = " ".join(str(text).split())
        self.robot_speech.append((self.frame, text))
        self.emit("robot_said", text=text)
        if self.human is not None:
            self.human.hear(self, text)

    def human_says(self, text: str, kind: str) -> None:
        self.human_utterance = text
        self.utterance_count += 1
        self.emit("human_said", text=text, kind=kind)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        mujoco.mj_resetData(self.model, self.data)
        for a in self._finger_qadr:
            self.data.qpos[a] = MAX_WIDTH / 2
        self.data.ctrl[:] = MAX_WIDTH / 2
        self._warnings = np.array([self.data.warning[w].number for w in _PHYSICS_WARNINGS])
        self.ee_pos = HOME_POS + self.np_random.uniform(-0.02, 0.02, 3)
        self.ee_rot = np.eye(3)
        self.width_target = MAX_WIDTH
        self.held = None
        self._width_before: float | None = None  # missed_grasps' finger width on the last frame
        self.human = None
        self.human_utterance, self.utterance_count = "", 0
        self.robot_speech, self.events, self.event_log = [], [], []
        self.frame, self.success, self._success_steps = 0, False, 0
        self._up_since = None
        self.plan, self.done_steps, self.reasoning_points = [], [], []
        for key in self.objects:
            self.park(key)
        self.reset_task(self.np_random, options)
        self.emit("episode_start", instruction=self.instruction)
        self._sync()
        info = self._info()
        self.events, self._reported = [], 0
        return self._obs(), info

    def _check_action(self, action) -> np.ndarray:
        try:
            a = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise ValueError(f"{self.task_id}: action must be a numeric array of shape (7,): {err}") from err
        if a.shape != (7,):
            raise ValueError(
                f"{self.task_id}: action has shape {a.shape}, expected (7,) = "
                "[dpos(3), drot axis-angle(3), gripper width(1)]"
            )
        if not np.all(np.isfinite(a)):
            bad = [i for i in range(7) if not np.isfinite(a[i])]
            raise ValueError(f"{self.task_id}: action has non-finite entries at indices {bad}: {a.tolist()}")
        return np.clip(a, self.action_space.low, self.action_space.high)

    def step(self, action):
        a = self._check_action(action)
        # events recorded since the last info (the robot's speech between steps) go into this step's
        self.events, self._reported = self.events[self._reported :], 0
        self.frame += 1
        self.ee_pos = np.clip(self.ee_pos + a[:3], WORKSPACE_LOW, WORKSPACE_HIGH)
        self.ee_rot = geo.rotvec_to_mat(a[3:6]) @ self.ee_rot
        u, s, vt = np.linalg.svd(self.ee_rot)  # keep it orthonormal
        self.ee_rot = u @ vt
        self.width_target = float(a[6])
        prev_width = self.finger_width()
        ctrl = self.width_target if self.held is None else max(self.width_target, self.held.grasp_width)
        self.data.ctrl[:] = ctrl / 2.0
        self.data.mocap_pos[self._ee_mocap] = self.ee_pos
        self.data.mocap_quat[self._ee_mocap] = geo.mat_to_quat(self.ee_rot)
        mujoco.mj_step(self.model, self.data, nstep=self.n_substeps)
        reason = self._physics_problem()
        if reason is not None:
            log.warning("%s: %s at frame %d; truncating the episode", self.task_id, reason, self.frame)
            mujoco.mj_resetData(self.model, self.data)
            self._warnings = np.array([self.data.warning[w].number for w in _PHYSICS_WARNINGS])
            self.emit("physics_unstable", reason=reason)
            self._sync()
            info = self._info()
            info["truncation_reason"] = reason
            return self._obs(), 0.0, False, True, info
        self._gripper_logic(prev_width)
        self._follow()
        if self.human is not None:
            self.human.update(self)
        self.update_task()
        self._follow()
        self._sync()
        reward = 0.0
        if self.success:
            if self._success_steps == 0:
                reward = 1.0
                self.emit("success")
            self._success_steps += 1
        terminated = self.success and self._success_steps > self.terminate_after_success
        terminated = terminated or self._failed()
        return self._obs(), reward, bool(terminated), False, self._info()

    def _failed(self) -> bool:
        return False

    def _physics_problem(self) -> str | None:
        now = np.array([self.data.warning[w].number for w in _PHYSICS_WARNINGS])
        grew = now > self._warnings
        self._warnings = now
        if grew.any():
            names = [mujoco.mjtWarning(w).name for w, g in zip(_PHYSICS_WARNINGS, grew) if g]
            return f"physics_unstable ({', '.join(names)})"
        if not (np.all(np.isfinite(self.data.qpos)) and np.all(np.isfinite(self.data.qvel))):
            return "physics_unstable (non-finite qpos/qvel)"
        return None

    def _gripper_logic(self, prev_width: float) -> None:
        width = self.finger_width()
        if self.held is not None:
            if self.width_target > self.held.grasp_width + 0.006:
                self.release()
            return
        tcp = self.ee_pos
        best, best_d = None, np.inf
        for o in self.objects.values():
            if not (o.active and o.spec.graspable) or o.container is not None:
                continue
            gw = o.grasp_width
            if not (prev_width > gw + 0.002 and width <= gw + 0.004):
                continue
            d = o.grasp_point() - tcp
            if np.hypot(d[0], d[1]) < 0.022 and abs(d[2]) < 0.022:
                dist = float(np.linalg.norm(d))
                if dist < best_d:
                    best, best_d = o, dist
        if best is not None:
            self._attach(best)
        elif prev_width > 0.012 >= width:
            self.emit("closed_empty", pos=tcp.round(4).tolist())

    def _attach(self, o: SceneObject) -> None:
        self.held, o.held, o.container = o, True, None
        # pose of the object in the gripper frame, kept while it is held
        o.rel = self.ee_rot.T @ (o.pos - self.ee_pos)
        o._rel_rot = self.ee_rot.T @ o.rot  # type: ignore[attr-defined]
        self.emit("grasped", object=o.key, firm=bool(self.width_target < 0.5 * o.grasp_width))
        self.on_grasped(o)

    def on_human(self, text: str, kind: str) -> None:
        """Task hook after the simulated human spoke (``kind``: request, answer, intervention)."""

    def on_grasped(self, obj: SceneObject) -> None:
        """Task hook after an object was grasped."""

    def _follow(self) -> None:
        if self.held is not None:
            o = self.held
            o.pos = self.ee_pos + self.ee_rot @ o.rel
            o.rot = self.ee_rot @ o._rel_rot  # type: ignore[attr-defined]
        for o in self.objects.values():
            if o.container is not None:
                o.pos = self.objects[o.container].pos + o.rel

    def _sync(self) -> None:
        d = self.data
        d.mocap_pos[self._ee_mocap] = self.ee_pos
        d.mocap_quat[self._ee_mocap] = geo.mat_to_quat(self.ee_rot)
        q = self._quat
        for o in self.objects.values():
            d.mocap_pos[o.mocap_id] = o.pos
            mujoco.mju_mat2Quat(q, o.rot.reshape(-1))
            d.mocap_quat[o.mocap_id] = q
        mujoco.mj_forward(self.model, d)

    # ------------------------------------------------------------------ observations
    def _vis_points(self, o: SceneObject) -> np.ndarray:
        pts = getattr(o, "_vis_local", None)
        if pts is None:
            h = o.half
            pts = np.asarray(
                o.spec.vis_points
                or (
                    (0.0, 0.0, 0.0),
                    (0.6 * h[0], 0.6 * h[1], 0.7 * h[2]),
                    (-0.6 * h[0], 0.6 * h[1], 0.7 * h[2]),
                    (0.6 * h[0], -0.6 * h[1], 0.7 * h[2]),
                    (-0.6 * h[0], -0.6 * h[1], 0.7 * h[2]),
                ),
                dtype=np.float64,
            )
            o._vis_local = pts  # type: ignore[attr-defined]
        return pts

    def _static_row(self, o: SceneObject) -> np.ndarray:
        """The columns of ``o``'s row that do not move: category, colour, size and shape (cached per
        catalogue entry, so a reset that draws other objects gets other templates)."""
        cache = self._row_templates
        key = (o.key, id(o.entry))
        row = cache.get(key)
        if row is None:
            rgb = o.spec.rgb or o.entry.rgb
            shape = [1.0 if o.entry.shape == s else 0.0 for s in SHAPES]
            row = np.zeros(OBJECT_DIM, np.float64)
            row[[_COL["category"], _COL["visible"]]] = (o.entry.category_id, 1.0)
            row[_COL["r"] : _COL["r"] + 3] = rgb
            row[_COL["size_x"] : _COL["size_x"] + 3] = 2.0 * o.half
            row[_COL["size_x"] + 3 : _COL["size_x"] + 3 + len(SHAPES)] = shape
            cache[key] = row
        return row

    def visible_mask(self) -> np.ndarray:
        """Per row: at least one ray from the base camera to a sample point of the object (inside
        the camera frustum) hits the object first. The points of all objects are projected at once
        and their rays go to MuJoCo in one ``mj_multiRay`` call."""
        cam = self.data.cam_xpos[self._base_cam].copy()
        cam_r = self.data.cam_xmat[self._base_cam].reshape(3, 3)
        tan_y = float(np.tan(np.deg2rad(self.model.cam_fovy[self._base_cam]) / 2.0))
        objs = [self.objects[key] for key in self.row_keys]
        if not objs:
            return np.zeros(0, bool)
        local, valid = self._vis_table(objs)  # (N, P, 3), (N, P)
        pos = np.stack([o.pos for o in objs])
        rot = np.stack([o.rot for o in objs])
        world = pos[:, None, :] + np.einsum("npj,nij->npi", local, rot)
        pc = (world - cam) @ cam_r  # camera frame, looking along -z
        depth = -pc[..., 2]
        lim = tan_y * depth
        active = np.array([o.active for o in objs])
        in_view = (depth > 1e-3) & (np.abs(pc[..., 0]) <= lim) & (np.abs(pc[..., 1]) <= lim)
        inside = valid & active[:, None] & in_view
        visible = np.zeros(len(objs), bool)
        owners = np.nonzero(inside)[0]
        n = len(owners)
        if n == 0:
            return visible
        vec = np.ascontiguousarray((world[inside] - cam).reshape(-1))
        geomid = np.empty(n, np.int32)
        dist = np.empty(n, np.float64)
        mujoco.mj_multiRay(
            self.model, self.data, cam, vec, None, True, -1, geomid, dist, None, n, mujoco.mjMAXVAL
        )
        for i, g in zip(owners.tolist(), geomid.tolist()):
            if not visible[i] and g in objs[i].geom_ids:
                visible[i] = True
        return visible

    def _vis_table(self, objs: list[SceneObject]) -> tuple[np.ndarray, np.ndarray]:
        """Sample points of every row's object in its body frame, padded to one array (cached until
        the objects change)."""
        key = tuple(id(o) for o in objs) + tuple(id(o.entry) for o in objs)
        if self._vis_cache is None or self._vis_cache[0] != key:
            pts = [self._vis_points(o) for o in objs]
            p = max(len(x) for x in pts)
            local = np.zeros((len(objs), p, 3))
            valid = np.zeros((len(objs), p), bool)
            for i, x in enumerate(pts):
                local[i, : len(x)] = x
                valid[i, : len(x)] = True
            self._vis_cache = (key, local, valid)
        return self._vis_cache[1], self._vis_cache[2]

    def object_rows(self) -> np.ndarray:
        rows = np.zeros((self.num_objects, OBJECT_DIM), np.float32)
        tcp = self.ee_pos
        for i in np.flatnonzero(self.visible_mask()).tolist():
            o = self.objects[self.row_keys[i]]
            row = self._static_row(o).copy()
            r = o.rot
            yaw = np.arctan2(r[1, 0], r[0, 0])
            row[_COL["x"] : _COL["x"] + 3] = o.pos
            row[_COL["yaw_sin"]] = np.sin(yaw)
            row[_COL["yaw_cos"]] = np.cos(yaw)
            row[_COL["tilt"]] = np.arccos(min(1.0, max(-1.0, r[2, 2])))
            row[_COL["held"]] = 1.0 if o.held else 0.0
            # the object's grasp point relative to the gripper: what a reach has to close
            row[_COL["grasp_dx"] : _COL["grasp_dx"] + 3] = o.grasp_point() - tcp
            rows[i] = row
        return rows

    def proprio(self) -> np.ndarray:
        return np.array([*self.ee_pos, *geo.mat_to_rotvec(self.ee_rot), self.finger_width()], np.float32)

    def _render_cameras(self) -> tuple[np.ndarray, np.ndarray]:
        if self._renderer is None:
            self._renderer = CameraPairRenderer(self.model, self.image_size, ("base", "wrist"))
        base, wrist = self._renderer.render(self.data)
        return base, wrist

    def _obs(self) -> dict:
        if self.render_cameras:
            base, wrist = self._render_cameras()
        else:
            base = wrist = np.zeros((self.image_size, self.image_size, 3), np.uint8)
        return {
            "base_image": base,
            "wrist_image": wrist,
            "objects": self.object_rows(),
            "proprio": self.proprio(),
            "instruction": self.instruction,
            "human_utterance": self.human_utterance,
            "utterance_count": np.array(self.utterance_count, dtype=np.int64),
        }

    def _info(self) -> dict:
        self._reported = len(self.events)
        return {
            "success": bool(self.success),
            "events": [dict(e) for e in self.events],
            "plan_done": len(self.done_steps),
            **self.task_info(),
        }

    def render(self):
        if self.render_mode == "rgb_array":
            return self._render_cameras()[0]
        return None

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_renderer"] = None  # mujoco.Renderer holds a GL context: rebuilt lazily
        return state
