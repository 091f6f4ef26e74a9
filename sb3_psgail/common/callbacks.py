"""Callbacks: the PS-GAIL curriculum over the number of controlled vehicles."""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnvWrapper


class CurriculumCallback(BaseCallback):
    """Grow the number of vehicles each scene controls as training goes (the PS-GAIL curriculum).

    Every step of the rollout of policy iteration ``i`` runs at
    ``min(start + increment * (i // every_n_iterations), max_agents)`` vehicles per scene, iteration 0 included.
    ``i`` is the model's ``n_iterations`` (counted over its whole life, so a loaded model resumes its stage), or, for
    an algorithm without one, the rollouts this callback has seen. A driving env re-packs its instances only when all
    of them end together, which a rollout shorter than an episode never waits for; so when the stage changes (and at
    the first rollout, when the env's packing is not the stage's) the callback re-packs at the rollout's start: it
    calls ``env_method("set_agents_per_scene", k)``, resets the env, and marks every slot as an episode start, which
    also resets the recurrent states. The episodes cut short were already bootstrapped as truncated by the previous
    rollout. The paper: 10 agents, +10 every 200 iterations, up to 50, then a fine-tune stage with 100.

    :param start: agents per scene at iteration 0 (None: the training env's ``agents_per_scene`` when training starts;
        the env owns that setting)
    :param increment: agents added at each stage
    :param every_n_iterations: policy iterations per stage
    :param max_agents: upper bound (None: no bound)
    :param verbose: 1 prints each stage change
    """

    def __init__(
        self,
        start: int | None = 10,
        increment: int = 10,
        every_n_iterations: int = 200,
        max_agents: int | None = None,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        if start is not None and (isinstance(start, bool) or not isinstance(start, (int, np.integer)) or start < 1):
            raise ValueError(f"start must be an integer >= 1 or None (the env's agents_per_scene), got {start!r}")
        if increment < 0:
            raise ValueError(f"increment must be >= 0, got {increment}")
        if every_n_iterations < 1:
            raise ValueError(f"every_n_iterations must be >= 1, got {every_n_iterations}")
        if start is not None and max_agents is not None and max_agents < start:
            raise ValueError(f"max_agents ({max_agents}) must be >= start ({start})")
        self.start: int | None = None if start is None else int(start)
        self.increment = increment
        self.every_n_iterations = every_n_iterations
        self.max_agents = max_agents
        #: agents per scene the env's current packing was made at (None: not known)
        self._current: int | None = None
        self._n_rollouts = 0

    def agents_at(self, iteration: int) -> int:
        """Agents per scene at a policy iteration.

        :param iteration: policy iterations done so far
        """
        k = self._start() + self.increment * (iteration // self.every_n_iterations)
        return min(k, self.max_agents) if self.max_agents is not None else k

    def stage_at(self, iteration: int) -> int:
        """Curriculum stage (0-based) at a policy iteration."""
        if self.increment == 0:
            return 0
        stage = iteration // self.every_n_iterations
        if self.max_agents is not None:
            stage = min(stage, -(-(self.max_agents - self._start()) // self.increment))
        return stage

    def _start(self) -> int:
        if self.start is None:
            raise RuntimeError("start=None is read from the training env when training starts; it has not started")
        return self.start

    def _init_callback(self) -> None:
        if self.start is None:
            k = self.training_env.get_attr("agents_per_scene", indices=[0])[0]
            if k == "all":
                raise ValueError("start=None reads the env's agents_per_scene, which is 'all'; give start=<int>")
            if self.max_agents is not None and self.max_agents < int(k):
                raise ValueError(f"max_agents ({self.max_agents}) must be >= start (the env's agents_per_scene, {k})")
            self.start = int(k)
        # refuse a schedule the recordings cannot serve before any training happens
        top = self.agents_at(10**9) if self.max_agents is not None else None
        if top is not None:
            most = self.training_env.get_attr("max_agents_per_scene", indices=[0])[0]
            if top > most:
                raise ValueError(
                    f"the curriculum asks for up to {top} agents per scene but the recordings have at most {most} "
                    "vehicles present over a whole window"
                )
        # SB3 reset the env in _setup_learn before this runs, at whatever the env was set to: check it at the rollout
        self._current = None

    def _iteration(self) -> int:
        return int(getattr(self.model, "n_iterations", self._n_rollouts))

    def _packing(self, k: int) -> list[int]:
        """Instance sizes of a fresh packing at ``k``: per worker, full instances then the rest (see ``_pack``)."""
        base = self.training_env
        while isinstance(base, VecEnvWrapper):
            base = base.venv
        packing: list[int] = []
        for n in getattr(base, "slots_per_worker", (base.num_envs,)):
            packing += [k] * (n // k) + ([n % k] if n % k else [])
        return packing

    def _on_rollout_start(self) -> None:
        iteration = self._iteration()
        k = self.agents_at(iteration)
        if k != self._current:
            env = self.training_env
            env.env_method("set_agents_per_scene", k, indices=[0])
            if env.env_method("controlled_per_instance", indices=[0])[0] != self._packing(k):
                # re-pack now, or the rollout would run at the old stage until every episode ended
                self.model._last_obs = env.reset()  # type: ignore[assignment]
                self.model._last_episode_starts = np.ones((env.num_envs,), dtype=bool)
            if self.verbose >= 1:
                print(f"Curriculum: iteration {iteration}, {k} agents per scene")
            self._current = k  # the env holds the setting; the model reads it from there
        # recorded now, the values are dumped with the rollout they describe
        self.logger.record("curriculum/agents_per_scene", k)
        self.logger.record("curriculum/stage", self.stage_at(iteration))
        counts = self.training_env.env_method("controlled_per_instance", indices=[0])[0]
        self.logger.record("curriculum/n_scenes", len(counts))

    def _on_rollout_end(self) -> None:
        self._n_rollouts += 1

    def _on_step(self) -> bool:
        return True


#: The paper's two-phase schedule, as keyword arguments for :class:`CurriculumCallback` and the
#: algorithm. Phase 1: 1000 iterations of batch 10 000 at γ = 0.95 with 10 → 50 agents (+10 every 200); phase 2:
#: 200 iterations of batch 40 000 at γ = 0.99 with 100 agents.
PAPER_SCHEDULE: dict[str, dict[str, float | int]] = {
    "phase1": {
        "iterations": 1000,
        "batch_size": 10_000,
        "gamma": 0.95,
        "start": 10,
        "increment": 10,
        "every_n_iterations": 200,
        "max_agents": 50,
    },
    "phase2": {"iterations": 200, "batch_size": 40_000, "gamma": 0.99, "agents_per_scene": 100},
}
