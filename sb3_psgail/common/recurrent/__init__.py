"""Recurrent building blocks: a GRU actor-critic policy and a rollout buffer that yields one sequence per env slot."""

from sb3_psgail.common.recurrent.buffers import RecurrentSequenceRolloutBuffer
from sb3_psgail.common.recurrent.policies import GruActorCriticPolicy, GruMlpExtractor

__all__ = ["GruActorCriticPolicy", "GruMlpExtractor", "RecurrentSequenceRolloutBuffer"]
