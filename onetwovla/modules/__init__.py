"""The OneTwoVLA model (paper Sec. 3.1): backbone, decision head, reasoner, flow-matching action expert."""

from onetwovla.modules.cache import PrefixCache
from onetwovla.modules.config import GemmaConfig, OneTwoVLAConfig, VisionConfig
from onetwovla.modules.loss import OneTwoVLALoss
from onetwovla.modules.model import OneTwoVLA, Reasoning, pi0_parameter_name
from onetwovla.modules.tensordict_modules import (
    DECISION_LOGITS,
    DECISION_OUT,
    REASONING_LENGTHS,
    REASONING_TOKENS,
    ActionExpert,
    DecisionHead,
    PrefixEncoder,
    Reasoner,
)

__all__ = [
    "DECISION_LOGITS",
    "DECISION_OUT",
    "REASONING_LENGTHS",
    "REASONING_TOKENS",
    "ActionExpert",
    "DecisionHead",
    "GemmaConfig",
    "OneTwoVLA",
    "OneTwoVLAConfig",
    "OneTwoVLALoss",
    "PrefixCache",
    "PrefixEncoder",
    "Reasoner",
    "Reasoning",
    "VisionConfig",
    "pi0_parameter_name",
]
