"""Policy aliases of RecurrentTRPO."""

from sb3_psgail.common.recurrent.policies import GruActorCriticPolicy

MlpGruPolicy = GruActorCriticPolicy
