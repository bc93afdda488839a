"""Encoders and the four objectives of the CARL study (paper Q3), plus the random baseline."""

from models.encoders import MLP, ActionEncoder, StateGoalEncoder
from models.objectives import METHODS, TRAINED_METHODS, Method, build_method, info_nce

__all__ = ["MLP", "ActionEncoder", "StateGoalEncoder", "METHODS", "TRAINED_METHODS", "Method", "build_method",
           "info_nce"]
