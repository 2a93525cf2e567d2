"""The documented public path of :mod:`agents.training.safety_gym` (kept importable here)."""

from agents.training.safety_gym import Gymnasium2SafetyGymnasium as Gymnasium2SafetyGymnasium
from agents.training.safety_gym import SafetyGymnasium2Gymnasium as SafetyGymnasium2Gymnasium
