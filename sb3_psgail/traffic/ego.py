"""Built-in egos for a traffic env: IDM + MOBIL, constant velocity, the log, a pretrained driver or a saved model.

A user's own ego is any policy with SB3's ``predict``; these are for the CLI's ``simulate`` and for comparisons.
"""

from __future__ import annotations

import os
from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np

from sb3_psgail.evaluation.baselines import IDMDriver
from sb3_psgail.evaluation.drivers import _predict_recurrent, _recurrent_policy
from sb3_psgail.sim.features import NUM_FEATURES
from sb3_psgail.traffic.drivers import _pretrained_names, load_policy, model_file

if TYPE_CHECKING:
    from sb3_psgail.traffic.vec_env import TrafficVecEnv

#: the built-in egos by name
EGO_NAMES = ("idm", "constant_velocity", "replay")


class Ego:
    """Acts for the egos of a :class:`~sb3_psgail.traffic.vec_env.TrafficVecEnv`, one episode start at a time.

    :param kind: ``"idm"``, ``"constant_velocity"`` (``"cv"``), ``"replay"`` (the ego follows its log: build the env
        with :attr:`env_kwargs`), a pretrained driver's name, or a saved model's path
    """

    def __init__(self, kind: str | os.PathLike) -> None:
        name = {"cv": "constant_velocity"}.get(str(kind), str(kind))
        self.policy: Any = None
        if name not in EGO_NAMES:
            found = model_file(kind)
            if found is None:
                raise ValueError(
                    f"ego={str(kind)!r} is neither one of {', '.join(EGO_NAMES)}, a pretrained driver "
                    f"({', '.join(sorted(_pretrained_names()))}) nor an existing model file"
                )
            self.policy = load_policy(found[0])
            name = found[1]
        self.name = name
        self._idm = IDMDriver() if name == "idm" else None
        self._hidden: Any = None

    @property
    def env_kwargs(self) -> dict[str, Any]:
        """What the env must be built with for this ego: its observation, and ``ego_follows_log`` for ``replay``."""
        if self.policy is None:
            return {"ego_follows_log": self.name == "replay"}
        shape = tuple(self.policy.observation_space.shape)
        if shape == (NUM_FEATURES,):
            return {"observation": "features"}
        if len(shape) == 2 and shape[1] == 7:
            from sb3_psgail.traffic.ego_observation import KinematicsConfig

            return {"observation": "kinematics", "kinematics": KinematicsConfig(n_vehicles=shape[0])}
        raise ValueError(f"the ego model observes shape {shape}: neither the 66 features nor a kinematics table (N, 7)")

    def reset(self, env: TrafficVecEnv) -> None:
        """Start new episodes in every slot of ``env``."""
        if self._idm is not None:
            self._idm.reset(env.num_envs, np.random.default_rng(0))
        self._hidden = None
        self._starts = np.ones(env.num_envs, dtype=bool)

    def act(self, obs: np.ndarray, env: TrafficVecEnv) -> np.ndarray:
        """(n_envs, 2) normalised actions of the egos, from their observations and the env's state."""
        st = env.current_state()
        if self.policy is None:
            if self._idm is None:  # constant velocity, or the log (the env ignores the actions)
                return np.full((env.num_envs, 2), [0.0, 0.0], dtype=np.float32)
            return self._idm.act(obs, replace(st, controlled=env.ego_vehicles), env.sim).astype(np.float32)
        recurrent = _recurrent_policy(self.policy)
        if recurrent is None:
            return np.asarray(self.policy.predict(obs, deterministic=True)[0], dtype=np.float32)
        actions, self._hidden = _predict_recurrent(recurrent, np.asarray(obs, np.float32), self._hidden, self._starts, True)
        self._starts = np.zeros(env.num_envs, dtype=bool)
        return np.asarray(actions, dtype=np.float32)
