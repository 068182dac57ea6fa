"""Scripted experts: closed-loop waypoint scripts with noise that read the simulator state.

They stand in for the paper's teleoperated demonstrations (Sec. 3.2): each task script moves
through waypoints at a capped speed with Gaussian action noise and noisy grasp points, asks its
questions with ``env.say``, and recovers from injected failures (retract, reposition, regrasp).
Whenever the simulator records a reasoning point (episode start, a completed subtask, a detected
failure, an interaction turn) the expert holds still for ``PAUSE`` frames, so the reasoning
interval the annotation places there has frames in which the robot stands still, as the paper's
robot does while it reasons (Sec. 3.1).

>>> import gymnasium as gym, onetwovla.envs
>>> env = gym.make("onetwovla/GroundingSingle-v0", render_cameras=False)
>>> obs, _ = env.reset(seed=0)
>>> expert = make_expert(env, seed=0)
>>> action = expert.act(obs)
>>> action.shape
(7,)
"""

from __future__ import annotations

from collections.abc import Callable, Iterator

import numpy as np

from onetwovla.envs import geometry as geo
from onetwovla.envs.base import HOME_POS, MAX_DROT, MAX_WIDTH, TabletopEnv

PAUSE = 4  # frames the robot holds still while it reasons
SPEED = 0.03  # m per control step (0.6 m/s)
ROT_SPEED = 0.3
SAFE_Z = 0.24
REST_HOLD = 8  # frames held at the rest pose between Cocktail pours (``rest_between_pours``)


class ScriptedExpert:
    """Base class: ``act(obs) -> action`` runs the task's ``script()`` generator one step at a time."""

    def __init__(self, env, seed: int = 0, noise: float = 0.0015, grasp_noise: float = 0.004):
        self.env: TabletopEnv = env.unwrapped
        self.rng = np.random.default_rng(seed)
        self.noise = float(noise)
        self.grasp_noise = float(grasp_noise)
        self.width = MAX_WIDTH
        self._script: Iterator[np.ndarray] = self.script()
        self.finished = False
        self._pause_left = 0
        self._paused_for = -1
        # True while the last action was a free move (more than 1.5 cm from its waypoint): the
        # steps a collection may perturb (``run_expert(perturb=...)``), as the expert corrects them
        self.moving = False

    def script(self) -> Iterator[np.ndarray]:
        raise NotImplementedError

    def act(self, obs=None) -> np.ndarray:
        env = self.env
        self.moving = False
        points = env.reasoning_points
        if points and points[-1]["frame"] == env.frame and self._paused_for != env.frame:
            # the simulator marked a reasoning point (subtask done, failure, interaction): hold still
            self._paused_for, self._pause_left = env.frame, PAUSE
        if self._pause_left > 0 or env.success:
            self._pause_left -= 1
            return np.asarray(self._still(), dtype=np.float32)
        try:
            a = next(self._script)
        except StopIteration:
            self.finished = True
            a = self._still()
        return np.asarray(a, dtype=np.float32)

    # ------------------------------------------------------------------ primitives
    def _still(self) -> np.ndarray:
        return np.array([0, 0, 0, 0, 0, 0, self.width], np.float64)

    def hold(self, n: int = PAUSE) -> Iterator[np.ndarray]:
        for _ in range(n):
            yield self._still()

    def wait_until(self, cond: Callable[[], bool], max_steps: int = 200) -> Iterator[np.ndarray]:
        for _ in range(max_steps):
            if cond():
                return
            yield self._still()

    def grip(self, width: float, n: int = 3) -> Iterator[np.ndarray]:
        self.width = float(width)
        yield from self.hold(n)

    def jitter(self, pos, scale: float | None = None) -> np.ndarray:
        s = self.grasp_noise if scale is None else scale
        return np.asarray(pos, dtype=np.float64) + np.r_[self.rng.normal(0, s, 2), self.rng.normal(0, s / 2)]

    def move(
        self,
        pos,
        yaw: float = 0.0,
        tilt: float = 0.0,
        tol: float = 0.004,
        speed: float = SPEED,
        max_steps: int = 150,
        abort: Callable[[], bool] | None = None,
    ) -> Iterator[np.ndarray]:
        """Go to ``pos`` with the gripper turned by ``yaw`` and tilted by ``tilt`` about world x
        (stops early once ``abort()`` holds)."""
        target = np.asarray(pos, dtype=np.float64)
        r_target = geo.rot_x(tilt) @ geo.yaw_mat(yaw)
        env = self.env
        for _ in range(max_steps):
            if abort is not None and abort():
                return
            err = target - env.ee_pos
            rerr = geo.mat_to_rotvec(r_target @ env.ee_rot.T)
            dist = float(np.linalg.norm(err))
            if dist < tol and float(np.linalg.norm(rerr)) < 0.03:
                return
            step = err if dist <= speed else err / dist * speed
            if dist > 0.015:
                step = step + self.rng.normal(0, self.noise, 3)
                self.moving = True
            rn = float(np.linalg.norm(rerr))
            drot = rerr if rn <= ROT_SPEED else rerr / rn * ROT_SPEED
            yield np.r_[step, np.clip(drot, -MAX_DROT, MAX_DROT), self.width]

    def approach_and_grasp(
        self, point, yaw: float = 0.0, width: float = 0.0, above: float = 0.10, safe_z: float = SAFE_Z
    ) -> Iterator[np.ndarray]:
        """Rise to ``safe_z``, travel above ``point``, descend, close to ``width``."""
        p = np.asarray(point, dtype=np.float64)
        top = max(safe_z, p[2] + above)
        self.width = MAX_WIDTH
        yield from self.move(
            [self.env.ee_pos[0], self.env.ee_pos[1], max(top, self.env.ee_pos[2])], yaw=yaw, tol=0.02
        )
        yield from self.move([p[0], p[1], top], yaw=yaw, tol=0.01)
        yield from self.move(p, yaw=yaw, tol=0.003)
        yield from self.grip(width)

    def grasp_until_held(
        self, key: str, attempts: int = 3, scale: float | None = None, **approach
    ) -> Iterator[np.ndarray]:
        """Approach and grasp object ``key``; after a miss open, retract and aim again where it lies now."""
        env = self.env
        obj = env.objects[key]
        for _ in range(attempts):
            yield from self.approach_and_grasp(self.jitter(obj.grasp_point(), scale), yaw=0.0, **approach)
            if env.held is obj:
                return
            yield from self.grip(MAX_WIDTH, n=2)
            yield from self.move(env.ee_pos + np.array([0, 0, 0.06]), tol=0.01)  # retract

    def lift(self, dz: float = 0.12, yaw: float = 0.0) -> Iterator[np.ndarray]:
        p = self.env.ee_pos.copy()
        yield from self.move([p[0], p[1], p[2] + dz], yaw=yaw, tol=0.01)

    def place_at(self, point, yaw: float = 0.0, safe_z: float = SAFE_Z) -> Iterator[np.ndarray]:
        """Carry the held object above ``point``, lower it there and open."""
        p = np.asarray(point, dtype=np.float64)
        top = max(safe_z, p[2] + 0.08)
        yield from self.move(
            [self.env.ee_pos[0], self.env.ee_pos[1], max(top, self.env.ee_pos[2])], yaw=yaw, tol=0.02
        )
        yield from self.move([p[0], p[1], top], yaw=yaw, tol=0.01)
        yield from self.move(p, yaw=yaw, tol=0.005)
        yield from self.grip(MAX_WIDTH, n=2)

    def say(self, text: str) -> None:
        self.env.say(text)

    def new_events(self, kind: str) -> list[dict]:
        return [e for e in self.env.events if e["type"] == kind]


# ---------------------------------------------------------------------- Hotpot
class HotpotExpert(ScriptedExpert):
    def dip(self, key: str) -> Iterator[np.ndarray]:
        env = self.env
        yield from self.grasp_until_held(key)
        s = env.objects["strainer"]
        drop = self.jitter(s.pos + np.array([0.0, 0.0, 0.11]), 0.008)
        yield from self.place_at(drop)
        yield from self.move(env.ee_pos + np.array([0, 0, 0.06]), tol=0.01)

    def script(self) -> Iterator[np.ndarray]:
        env = self.env
        from onetwovla.envs.tasks.hotpot import COOK_STEPS

        done: list[str] = []
        while True:
            todo = [k for k in env.required if k not in done]
            if todo:
                key = todo[0]
                yield from self.dip(key)
                done.append(key)
                continue
            if env.interaction and not env.asked:
                # wait for the beef to cook; the human asks for a vegetable meanwhile
                yield from self.wait_until(lambda: env.utterance_count > 0, max_steps=60)
                if env.utterance_count == 0:
                    break
                env.asked = True
                self.say(env.question_text())
                yield from self.wait_until(lambda: env.utterance_count > 1, max_steps=30)
                continue
            break
        yield from self.wait_until(
            lambda: all(
                k in env.in_strainer and env.frame - env.in_strainer[k] >= COOK_STEPS - 6
                for k in env.required
            ),
            max_steps=COOK_STEPS + 5,
        )
        # grasp the strainer handle; the target is fixed when the approach starts
        yield from self.grasp_until_held("strainer", scale=0.002, above=0.08)
        yield from self.wait_until(
            lambda: all(env.frame - env.in_strainer.get(k, env.frame) >= COOK_STEPS for k in env.required),
            max_steps=COOK_STEPS + 5,
        )
        yield from self.lift(0.16)


EXPERTS: dict[str, type[ScriptedExpert]] = {"Hotpot": HotpotExpert}


def make_expert(env, seed: int = 0, **kwargs) -> ScriptedExpert:
    """The scripted expert of ``env``'s task (``env`` may be wrapped)."""
    task = env.unwrapped.task_id
    if task not in EXPERTS:
        raise KeyError(f"no scripted expert for task {task!r}; known: {sorted(EXPERTS)}")
    return EXPERTS[task](env, seed=seed, **kwargs)


# ---------------------------------------------------------------------- Cocktail
class CocktailExpert(ScriptedExpert):
    POUR_TILT = 1.75

    def script(self) -> Iterator[np.ndarray]:
        from onetwovla.envs.tasks.cocktail import GRASP_BELOW_TOP, QUESTION, key_of

        env = self.env
        if env.ask:
            self.say(QUESTION)
            yield from self.wait_until(lambda: env.known, max_steps=30)
        for _ in range(16):  # every pour, the interruption's put-back and one miss per bottle
            todo = env.remaining()
            if not todo:
                break
            name = todo[0]
            bottle = env.objects[key_of(name)]
            home = env.home[name] + np.array([0.0, 0.0, 0.07 - GRASP_BELOW_TOP])
            yield from self.approach_and_grasp(
                self.jitter(bottle.grasp_point(), 0.003), width=0.03, safe_z=0.34
            )
            if env.held is not bottle:
                continue
            yield from self.hold(2)
            if env.swapped and name not in env.ingredients:  # interrupted: put it back
                yield from self.lift(0.02)
                yield from self.place_at(home, safe_z=0.34)
                yield from self.move(env.ee_pos + np.array([0, 0, 0.1]), tol=0.01)
                continue
            yield from self.lift(0.12)
            glass = env.objects["glass"].pos
            pre = np.array([glass[0], glass[1] + GRASP_BELOW_TOP * np.sin(self.POUR_TILT), 0.22])
            yield from self.move([env.ee_pos[0], env.ee_pos[1], 0.34], tol=0.02)
            yield from self.move(self.jitter(pre, 0.003), tol=0.006)
            yield from self.move(env.ee_pos.copy(), tilt=self.POUR_TILT, tol=0.01)
            yield from self.wait_until(lambda n=name: n in env.poured, max_steps=12)
            yield from self.move(env.ee_pos.copy(), tilt=0.0, tol=0.01)
            yield from self.place_at(home, safe_z=0.34)
            yield from self.move(env.ee_pos + np.array([0, 0, 0.1]), tol=0.01)
            if env.rest_between_pours and env.remaining():
                # back to the rest pose the episode began in, still long enough to fill the proprio
                # history: the observation after a pour is then the one before it
                yield from self.move(self.jitter(HOME_POS, 0.01), tol=0.005)
                yield from self.hold(REST_HOLD)


# ---------------------------------------------------------------------- TomatoEgg
class TomatoEggExpert(ScriptedExpert):
    POUR_TILT = 1.75

    def pour(self, key: str) -> Iterator[np.ndarray]:
        env = self.env
        o = env.objects[key]
        firm = False
        for _attempt in range(4):  # a missed grasp, a slip, the firm regrasp
            slipped = env.slipped
            start = o.pos.copy()
            width = 0.0 if firm else 0.75 * o.grasp_width
            yield from self.approach_and_grasp(self.jitter(o.grasp_point(), 0.003), width=width, safe_z=0.26)
            lost = lambda: env.held is not o  # noqa: E731
            yield from self.move(env.ee_pos + np.array([0, 0, 0.12]), tol=0.01, abort=lost)
            m = env.objects["machine"].pos
            d = o.top() - o.grasp_point()
            pre = np.array([m[0], m[1] + float(np.linalg.norm(d)) * np.sin(self.POUR_TILT), 0.26])
            yield from self.move(self.jitter(pre, 0.003), tol=0.006, abort=lost)
            if lost():  # slipped while carried: regrasp firmly; closed beside it: retry where it lies
                firm = firm or env.slipped > slipped
                continue
            yield from self.move(env.ee_pos.copy(), tilt=self.POUR_TILT, tol=0.01)
            yield from self.wait_until(lambda: key in env.poured, max_steps=12)
            yield from self.move(env.ee_pos.copy(), tilt=0.0, tol=0.01)
            yield from self.place_at(start + (o.grasp_point() - o.pos), safe_z=0.26)
            yield from self.move(env.ee_pos + np.array([0, 0, 0.08]), tol=0.01)
            return

    def script(self) -> Iterator[np.ndarray]:
        from onetwovla.envs.tasks.tomato_egg import SPOON_HALF

        env = self.env
        yield from self.pour("oil")
        yield from self.pour("liquid")
        yield from self.wait_until(lambda: env.cooked_at is not None, max_steps=40)
        spoon = env.objects["spoon"]
        yield from self.approach_and_grasp(
            self.jitter(spoon.grasp_point(), 0.003), width=0.0, above=0.06, safe_z=0.26
        )
        yield from self.move(env.ee_pos + np.array([0, 0, 0.06]), tol=0.01)
        m = env.objects["machine"].pos
        off = spoon.grasp_point() - spoon.pos  # tip lies SPOON_HALF below the centre
        above = np.array([m[0], m[1], 0.36])
        yield from self.move(above, tol=0.01)
        yield from self.move([m[0], m[1], 0.04 + SPOON_HALF + off[2]], tol=0.006)  # tip into the food
        yield from self.hold(2)
        yield from self.move(above, tol=0.01)
        p = env.objects["plate"].pos
        yield from self.move([p[0], p[1], 0.36], tol=0.01)
        yield from self.move([p[0], p[1], 0.035 + SPOON_HALF + off[2]], tol=0.006)
        yield from self.move([p[0], p[1], 0.36], tol=0.01)
        yield from self.move(self.jitter(above, 0.003), tol=0.008)
        yield from self.grip(0.08, n=2)
        yield from self.move(env.ee_pos + np.array([0, 0, 0.04]), tol=0.01)


# ---------------------------------------------------------------------- Grounding
class GroundingExpert(ScriptedExpert):
    def script(self) -> Iterator[np.ndarray]:
        from onetwovla.envs.tasks.grounding import key_of

        env = self.env
        o = env.objects[key_of(env.target)]
        yaw = float(np.arctan2(o.rot[1, 0], o.rot[0, 0]))
        yield from self.approach_and_grasp(
            self.jitter(o.grasp_point(), 0.003), yaw=yaw, above=0.08, safe_z=0.16
        )
        yield from self.lift(0.14, yaw=yaw)


EXPERTS.update(
    {
        "Cocktail": CocktailExpert,
        "TomatoEgg": TomatoEggExpert,
        "GroundingSingle": GroundingExpert,
        "GroundingOpenWorld": GroundingExpert,
    }
)
