from sb3_psgail.trpo_recurrent.policies import MlpGruPolicy
from sb3_psgail.trpo_recurrent.trpo_recurrent import RecurrentTRPO

__all__ = ["MlpGruPolicy", "RecurrentTRPO"]
