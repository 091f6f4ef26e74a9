"""The package's gymnasium environment ids, registered on ``import sb3_psgail`` by their string entry points.

Registration imports neither the environments nor torch: gymnasium imports the entry point's module when
``gymnasium.make`` is first called with the id. ``gymnasium.make("sb3_psgail:sb3_psgail/NGSIM-v0")`` works too, since
gymnasium imports the module named before the colon (this package) and then finds the id here.
"""

from __future__ import annotations

#: id -> entry point (``module:attribute``)
ENV_IDS: dict[str, str] = {
    "sb3_psgail/NGSIM-v0": "sb3_psgail.envs.single_agent:NGSIMEnv",
    "sb3_psgail/Traffic-v0": "sb3_psgail.traffic.env:TrafficEnv",
}


def register_envs() -> list[str]:
    """Register every id of :data:`ENV_IDS` that gymnasium does not hold yet (nothing when gymnasium is absent).

    :return: the ids registered by this call
    """
    try:
        import gymnasium as gym
    except ImportError:  # the numpy-only parts of the package do not need gymnasium
        return []
    added = []
    for env_id, entry_point in ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry_point)
            added.append(env_id)
    return added
