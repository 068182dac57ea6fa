"""Keys and shapes of the policy state that travels in the tensordict between control steps.

The state of Algorithm 1 (paper Sec. 3.1) per env: the reasoning R in force, the reference
observation I_ref (objects and/or images), the interaction text appended to the instruction, the
proprio history, the temporal-ensemble buffer, counters for the evaluation, and the per-step
outputs (decision, the robot's utterance). Everything is a tensor (text as UTF-8 bytes, see
:mod:`onetwovla.policy.text`) declared through a ``TensorDictPrimer`` on the env, so collectors
and batched envs keep it and reset it per env.

=================================  =======  ===============  =========================================
key                                dtype    shape (per env)  meaning
=================================  =======  ===============  =========================================
``policy.reasoning``               uint8    (L_r,)           R as UTF-8 bytes (``reasoning_len`` used)
``policy.interaction``             uint8    (M_i, L_i)       interaction lines ("Human: ...", "Robot: ...")
``policy.num_interaction``         int64    ()               lines in use
``policy.utterance_seen``          int64    ()               last human ``utterance_count`` read
``policy.ref_objects``             float32  (K, D_obj)       object rows at the latest reasoning step
``policy.ref_images``              uint8    (C, 3, H, W)     camera images at the latest reasoning step
``policy.proprio_history``         float32  (T_h, D_s)       last T_h proprio rows, oldest first
``policy.chunks``                  float32  (M_e, H_a, D_a)  temporal-ensemble buffer, newest first
``policy.chunk_age``               int64    (M_e,)           steps since each chunk (-1 empty)
``policy.since_query``             int64    ()               control steps since the model last acted
``policy.gripper_command``         float32  ()               the gripper command executed last step
``policy.consecutive_reasoning``   int64    ()               reasoning calls since the last action
``policy.started`` / ``finished``  bool     ()               reasoned once / R said the task is done
``policy.hold_steps``              int64    ()               steps left standing still (reasoning latency)
``policy.num_reasoning``           int64    ()               reasoning calls this episode
``policy.num_unparseable``         int64    ()               generated reasoning that did not parse
``policy.num_truncated``           int64    ()               reasoning read up to a repeated field
``policy.num_forced_act``          int64    ()               times the reasoning bound forced an action
``policy.num_act_calls``           int64    ()               act-mode calls this episode
``policy.reasoning_time``          float32  ()               modelled reasoning seconds (latency model;
                                                             dual-system: System Two's busy steps so far)
``policy.reasoning_wall``          float32  ()               measured reasoning seconds on this machine
``policy.decision``                int64    ()               this step: BOR=1, BOA=0, -1 no model call
``policy.holding``                 bool     ()               this step: standing still while reasoning
``policy.utterance``               uint8    (L_u,)           what the robot says this step (question)
``dual.*``                                                   dual-system: the answer in flight
=================================  =======  ===============  =========================================
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torchrl.data import Composite, Unbounded

# env observation keys (onetwovla.envs contract, after the text transform)
OBS_BASE_IMAGE = "base_image"
OBS_WRIST_IMAGE = "wrist_image"
OBS_OBJECTS = "objects"
OBS_PROPRIO = "proprio"
OBS_INSTRUCTION = "instruction"
OBS_UTTERANCE = "human_utterance"
OBS_UTTERANCE_COUNT = "utterance_count"
INSTRUCTION_BYTES = "instruction.bytes"
INSTRUCTION_LEN = "instruction.len"
UTTERANCE_BYTES = "human_utterance.bytes"
UTTERANCE_LEN = "human_utterance.len"
PROPRIO_GRIPPER = 6  # proprio column of the gripper width
STAY_M = 0.01
"""An end effector within this distance (1 cm) of a reference pose, with the fingers within
``STAY_GRIP_M`` of its opening, counts as staying in place (a hold, or a hover too small to get
anywhere: the scripted experts move up to 3 cm per step)."""
STAY_GRIP_M = 0.002


def in_place(proprio: torch.Tensor, ref: torch.Tensor, radius: float = STAY_M) -> torch.Tensor:
    """(...) bool: proprio rows (..., D_s) within ``radius`` and ``STAY_GRIP_M`` of ``ref``."""
    ee = (proprio[..., :3] - ref[..., :3]).norm(dim=-1) < radius
    return ee & ((proprio[..., PROPRIO_GRIPPER] - ref[..., PROPRIO_GRIPPER]).abs() < STAY_GRIP_M)


REASONING = "policy.reasoning"
REASONING_LEN = "policy.reasoning_len"
INTERACTION = "policy.interaction"
INTERACTION_LEN = "policy.interaction_len"
NUM_INTERACTION = "policy.num_interaction"
UTTERANCE_SEEN = "policy.utterance_seen"
REF_OBJECTS = "policy.ref_objects"
REF_IMAGES = "policy.ref_images"
PROPRIO_HISTORY = "policy.proprio_history"
CHUNKS = "policy.chunks"
CHUNK_AGE = "policy.chunk_age"
SINCE_QUERY = "policy.since_query"
CONSECUTIVE = "policy.consecutive_reasoning"
STARTED = "policy.started"
FINISHED = "policy.finished"
HOLD_STEPS = "policy.hold_steps"
IN_PLACE = "policy.in_place"
PLACE_ANCHOR = "policy.place_anchor"
GRIPPER_COMMAND = "policy.gripper_command"
NUM_REASONING = "policy.num_reasoning"
NUM_UNPARSEABLE = "policy.num_unparseable"
NUM_TRUNCATED = "policy.num_truncated"
NUM_FORCED_ACT = "policy.num_forced_act"
NUM_ACT_CALLS = "policy.num_act_calls"
REASONING_TIME = "policy.reasoning_time"
REASONING_WALL = "policy.reasoning_wall"
DECISION = "policy.decision"
HOLDING = "policy.holding"
UTTERANCE = "policy.utterance"
UTTERANCE_OUT_LEN = "policy.utterance_len"
# dual-system: System Two's answer in flight
PENDING = "dual.pending"
PENDING_LEN = "dual.pending_len"
COUNTDOWN = "dual.countdown"
PENDING_REF_OBJECTS = "dual.pending_ref_objects"
PENDING_REF_IMAGES = "dual.pending_ref_images"
SINCE_CALL = "dual.since_call"

NO_CALL = -1


@dataclass(frozen=True)
class StateLayout:
    """Shapes of the per-env policy state (see the module table)."""

    max_objects: int = 8
    object_dim: int = 16
    num_cameras: int = 2
    image_size: int = 64
    state_dim: int = 7
    action_dim: int = 7
    action_horizon: int = 8
    ensemble_slots: int = 2
    history_len: int = 6
    use_objects: bool = True
    use_images: bool = False
    reasoning_bytes: int = 2048
    line_bytes: int = 256
    max_lines: int = 8
    utterance_bytes: int = 256
    dual_system: bool = False

    @classmethod
    def for_model(cls, model_cfg, policy_cfg, dual_system: bool = False) -> StateLayout:
        """The layout a policy needs to drive a model of ``model_cfg`` (a ``OneTwoVLAConfig``)
        under ``policy_cfg`` (a ``PolicyConfig``): shapes from the model, ensemble slots and
        proprio history length from the policy."""
        from onetwovla.policy.ensemble import slots_needed

        return cls(
            max_objects=model_cfg.max_objects,
            object_dim=model_cfg.object_dim,
            num_cameras=model_cfg.num_cameras,
            image_size=model_cfg.image_size,
            state_dim=model_cfg.state_dim,
            action_dim=model_cfg.action_dim,
            action_horizon=model_cfg.action_horizon,
            ensemble_slots=slots_needed(model_cfg.action_horizon, policy_cfg.replan_every),
            history_len=policy_cfg.state_offsets[0] + 1,
            use_objects=model_cfg.uses_objects,
            use_images=model_cfg.uses_pixels,
            dual_system=dual_system,
        )

    def specs(self) -> dict[str, tuple[tuple[int, ...], torch.dtype, float]]:
        """``key -> (shape, dtype, default)``."""
        i64, f32, u8, b = torch.int64, torch.float32, torch.uint8, torch.bool
        s: dict[str, tuple[tuple[int, ...], torch.dtype, float]] = {
            REASONING: ((self.reasoning_bytes,), u8, 0),
            REASONING_LEN: ((), i64, 0),
            INTERACTION: ((self.max_lines, self.line_bytes), u8, 0),
            INTERACTION_LEN: ((self.max_lines,), i64, 0),
            NUM_INTERACTION: ((), i64, 0),
            UTTERANCE_SEEN: ((), i64, 0),
            PROPRIO_HISTORY: ((self.history_len, self.state_dim), f32, 0),
            CHUNKS: ((self.ensemble_slots, self.action_horizon, self.action_dim), f32, 0),
            CHUNK_AGE: ((self.ensemble_slots,), i64, -1),
            SINCE_QUERY: ((), i64, 0),
            CONSECUTIVE: ((), i64, 0),
            STARTED: ((), b, 0),
            FINISHED: ((), b, 0),
            HOLD_STEPS: ((), i64, 0),
            IN_PLACE: ((), i64, 0),
            PLACE_ANCHOR: ((self.state_dim,), f32, 0),
            GRIPPER_COMMAND: ((), f32, 0),
            NUM_REASONING: ((), i64, 0),
            NUM_UNPARSEABLE: ((), i64, 0),
            NUM_TRUNCATED: ((), i64, 0),
            NUM_FORCED_ACT: ((), i64, 0),
            NUM_ACT_CALLS: ((), i64, 0),
            REASONING_TIME: ((), f32, 0),
            REASONING_WALL: ((), f32, 0),
            DECISION: ((), i64, NO_CALL),
            HOLDING: ((), b, 0),
            UTTERANCE: ((self.utterance_bytes,), u8, 0),
            UTTERANCE_OUT_LEN: ((), i64, 0),
        }
        if self.use_objects:
            s[REF_OBJECTS] = ((self.max_objects, self.object_dim), f32, 0)
        if self.use_images:
            s[REF_IMAGES] = ((self.num_cameras, 3, self.image_size, self.image_size), u8, 0)
        if self.dual_system:
            s[PENDING] = ((self.reasoning_bytes,), u8, 0)
            s[PENDING_LEN] = ((), i64, 0)
            s[COUNTDOWN] = ((), i64, -1)
            s[SINCE_CALL] = ((), i64, 0)
            if self.use_objects:
                s[PENDING_REF_OBJECTS] = ((self.max_objects, self.object_dim), f32, 0)
            if self.use_images:
                s[PENDING_REF_IMAGES] = ((self.num_cameras, 3, self.image_size, self.image_size), u8, 0)
        return s

    def composite(self, batch: tuple[int, ...] = ()) -> Composite:
        return Composite(
            {k: Unbounded(shape=(*batch, *shape), dtype=dt) for k, (shape, dt, _) in self.specs().items()},
            shape=batch,
        )

    def primer(self):
        """A ``TensorDictPrimer`` declaring and resetting the state (put it on each single env)."""
        from torchrl.envs import TensorDictPrimer

        return TensorDictPrimer(
            self.composite(), default_value={k: d for k, (_, _, d) in self.specs().items()}
        )

    def initial(self, batch: tuple[int, ...] = ()) -> dict[str, torch.Tensor]:
        return {k: torch.full((*batch, *shape), d, dtype=dt) for k, (shape, dt, d) in self.specs().items()}

    @property
    def state_keys(self) -> list[str]:
        return list(self.specs())
