"""The documented public path of :mod:`agents.training.callbacks` (kept importable here)."""

from agents.training.callbacks import EPISODE_KEYS as EPISODE_KEYS
from agents.training.callbacks import EpisodeSafetyStats as EpisodeSafetyStats
