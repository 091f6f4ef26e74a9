"""Driver models as pure array maths: the Intelligent Driver Model and MOBIL, vectorised over vehicles.

A floor package (numpy only, it imports nothing else of ours), as Waymax keeps its IDM in ``waymax/agents``: the
synthetic traffic generator (:mod:`sb3_psgail.data.synthetic`) and the IDM baseline driver
(:class:`sb3_psgail.evaluation.baselines.IDMDriver`) both call it, and the simulator may too, without an import
arrow between loaders and simulator.
"""

from sb3_psgail.agents.idm import idm_acceleration, mobil_incentive, mobil_is_safe

__all__ = ["idm_acceleration", "mobil_incentive", "mobil_is_safe"]
