"""Callbacks: the PS-GAIL curriculum over the number of controlled vehicles."""

from __future__ import annotations

from stable_baselines3.common.callbacks import BaseCallback


class CurriculumCallback(BaseCallback):
    """Grow the number of vehicles each scene controls as training goes (the PS-GAIL curriculum).

    At policy iteration ``i`` (counted over the model's whole life, so a loaded model resumes its stage) the env
    controls ``min(start + increment * (i // every_n_iterations), max_agents)`` vehicles per scene. The change is sent
    with ``env_method("set_agents_per_scene", k)`` after a rollout and takes effect when the scenes are next re-packed.
    The paper: 10 agents, +10 every 200 iterations, up to 50, then a fine-tune stage with 100.

    :param start: agents per scene at iteration 0
    :param increment: agents added at each stage
    :param every_n_iterations: policy iterations per stage
    :param max_agents: upper bound (None: no bound)
    :param verbose: 1 prints each stage change
    """

    def __init__(
        self,
        start: int = 10,
        increment: int = 10,
        every_n_iterations: int = 200,
        max_agents: int | None = None,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        if start < 1:
            raise ValueError(f"start must be >= 1, got {start}")
        if increment < 0:
            raise ValueError(f"increment must be >= 0, got {increment}")
        if every_n_iterations < 1:
            raise ValueError(f"every_n_iterations must be >= 1, got {every_n_iterations}")
        if max_agents is not None and max_agents < start:
            raise ValueError(f"max_agents ({max_agents}) must be >= start ({start})")
        self.start = start
        self.increment = increment
        self.every_n_iterations = every_n_iterations
        self.max_agents = max_agents
        self._current: int | None = None

    def agents_at(self, iteration: int) -> int:
        """Agents per scene at a policy iteration.

        :param iteration: policy iterations done so far
        """
        k = self.start + self.increment * (iteration // self.every_n_iterations)
        return min(k, self.max_agents) if self.max_agents is not None else k

    def stage_at(self, iteration: int) -> int:
        """Curriculum stage (0-based) at a policy iteration."""
        if self.increment == 0:
            return 0
        stage = iteration // self.every_n_iterations
        if self.max_agents is not None:
            stage = min(stage, -(-(self.max_agents - self.start) // self.increment))
        return stage

    def _init_callback(self) -> None:
        # refuse a schedule the recordings cannot serve before any training happens
        top = self.agents_at(10**9) if self.max_agents is not None else None
        if top is not None:
            most = self.training_env.get_attr("max_agents_per_scene", indices=[0])[0]
            if top > most:
                raise ValueError(
                    f"the curriculum asks for up to {top} agents per scene but the recordings have at most {most} "
                    "vehicles present over a whole window"
                )
        self._apply(self._iteration())

    def _iteration(self) -> int:
        return int(getattr(self.model, "n_iterations", 0))

    def _apply(self, iteration: int) -> None:
        k = self.agents_at(iteration)
        if k != self._current:
            self.training_env.env_method("set_agents_per_scene", k, indices=[0])
            if self.verbose >= 1 and self._current is not None:
                print(f"Curriculum: iteration {iteration}, {k} agents per scene")
            self._current = k
            if hasattr(self.model, "agents_per_scene"):
                self.model.agents_per_scene = k
        self.logger.record("curriculum/agents_per_scene", k)
        self.logger.record("curriculum/stage", self.stage_at(iteration))
        n_scenes = self.training_env.env_method("controlled_per_instance", indices=[0])[0]
        self.logger.record("curriculum/n_scenes", len(n_scenes))

    def _on_rollout_end(self) -> None:
        # the rollout just collected belongs to iteration n_iterations; the next one may be a new stage
        self._apply(self._iteration() + 1)

    def _on_step(self) -> bool:
        return True


#: The paper's two-phase schedule (REFERENCE §5), as keyword arguments for :class:`CurriculumCallback` and the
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
