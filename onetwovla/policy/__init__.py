"""Inference policies: OneTwoVLA's adaptive reasoning/acting (Algorithm 1) and the two baselines.

* :class:`OneTwoPolicy` - Algorithm 1 (``method="onetwovla"``) or pi0-style flat (``method="flat"``).
* :class:`DualSystemPolicy` - System Two every K steps with modelled latency, System One acting.
* :mod:`onetwovla.policy.ensemble` - temporal ensembling of overlapping chunks (appendix "Deployment").
* :class:`LatencyModel` - reasoning-time accounting (paper Table "Computation times").
* :func:`make_env` - a task env with the text, speech and policy-state transforms.
"""

from onetwovla.policy.adaptive import OneTwoPolicy, PolicyConfig
from onetwovla.policy.backend import ModelBackend, ObsBatch
from onetwovla.policy.dual_system import DualSystemConfig, DualSystemPolicy
from onetwovla.policy.env import make_env
from onetwovla.policy.latency import LatencyModel
from onetwovla.policy.layout import StateLayout

__all__ = [
    "DualSystemConfig",
    "DualSystemPolicy",
    "LatencyModel",
    "ModelBackend",
    "ObsBatch",
    "OneTwoPolicy",
    "PolicyConfig",
    "StateLayout",
    "make_env",
]
