"""What ``train`` prints while it trains: one compact line every ``--log-every`` iterations, and plain words when the
driver is far from the experts."""

from __future__ import annotations

import time
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback


class LineCallback(BaseCallback):
    """Every ``every`` iterations, one line: iteration, pairs, validation RMSE against constant velocity, accel
    realism, and a plain-words flag when the driver is far from the experts."""

    def __init__(self, every: int, validation: Any, horizon: int, seed: int) -> None:
        super().__init__(0)
        self.every = every
        self.validation = validation
        self.horizon = horizon
        self.seed = seed
        self._sim: Any = None
        self._cv: float | None = None
        self._t0 = time.perf_counter()
        self._last = -1

    def _eval(self, method: Any) -> Any:
        from sb3_psgail.evaluation import evaluate

        return evaluate(
            method,
            None,
            simulator=self._sim,
            n_controlled="all",
            n_rollouts=LINE_ROLLOUTS,
            horizon=self.horizon,
            seed=self.seed,
        )

    def _on_training_start(self) -> None:
        if self.validation is not None and self._sim is None:
            from sb3_psgail.evaluation.baselines import ConstantVelocityDriver
            from sb3_psgail.sim.simulator import Simulator

            self._sim = Simulator(self.validation.scenes)
            self._cv = _final_rmse(self._eval(ConstantVelocityDriver()))

    def _on_step(self) -> bool:
        return True

    def _on_rollout_start(self) -> None:
        # between iterations: the policy after n updates, before it collects iteration n + 1
        n = int(getattr(self.model, "n_iterations", 0))
        if n > 0 and n % self.every == 0 and n != self._last:
            self._print(n)

    def _on_training_end(self) -> None:
        n = int(getattr(self.model, "n_iterations", 0))
        if n > 0 and n != self._last:
            self._print(n)

    def _print(self, n: int) -> None:
        self._last = n
        print(self.line(n), flush=True)

    def line(self, n: int) -> str:
        """The line of iteration ``n``."""
        parts = [f"iter {n:4d}", f"pairs {self.model.num_timesteps:,}".replace(",", " ")]
        if self._sim is not None:
            df = self._eval(self.model)
            rmse = _final_rmse(df)
            h = self.horizon * float(self.validation.scenes[0].dt)
            assert self._cv is not None
            parts.append(f"val RMSE @{h:g} s {rmse:.2f} m (constant velocity {self._cv:.2f} m, {rmse / self._cv:.2f}x)")
            ratio = _accel_ratio(df)
            parts.append(f"mean |accel| {ratio:.1f}x the experts'")
            flag = far_from_experts(df)
            if flag:
                parts.append(f"<- {flag}")
        parts.append(f"{time.perf_counter() - self._t0:.0f} s")
        return "  ".join(parts)


#: rollouts behind each compact line (few: the line is a trend, the verdict at the end is the measurement)
LINE_ROLLOUTS = 5


def line_callback(every: int, validation: Any, horizon: int, seed: int) -> LineCallback | None:
    """The callback of ``train --log-every`` (None for 0).

    :param every: iterations between lines
    :param validation: the run's :class:`~sb3_psgail.cli.protocol.Validation`, or None (then no RMSE is shown)
    :param horizon: steps per rollout
    :param seed: seed of the sampled instances
    """
    if every <= 0:
        return None
    return LineCallback(every, validation, horizon, seed)


def _final_rmse(df: Any) -> float:
    """Position RMSE at the last step of the rollouts. Units: m"""
    last = df[df["step"] == df["step"].max()]
    err = (last["x"] - last["logged_x"]) ** 2 + (last["y"] - last["logged_y"]) ** 2
    return float(err.mean() ** 0.5)


def _accel_ratio(df: Any) -> float:
    """Mean |accel| of the simulated vehicles over that of the log on the same steps."""
    logged = float(df["logged_accel"].abs().mean())
    return float(df["accel"].abs().mean()) / logged if logged > 0 else float("inf")


#: how far from the experts a diagnostic may be before the compact line says so in words
FAR_RATIO = 3.0


def far_from_experts(df: Any) -> str:
    """A plain-words warning when the rollouts are far from the log, else ``""``.

    :param df: rows of :func:`~sb3_psgail.evaluation.evaluate`
    """
    flags = []
    ratio = _accel_ratio(df)
    if ratio > FAR_RATIO:
        flags.append(f"mean |accel| {ratio:.0f}x the experts'")
    for col, what in (("is_colliding", "in collision"), ("is_offroad", "off the road"), ("hard_brake", "braking hard")):
        sim, log = float(df[col].mean()), float(df[f"logged_{col}"].mean()) if f"logged_{col}" in df else 0.0
        if sim > 0.02 and sim > FAR_RATIO * log:
            flags.append(f"{100 * sim:.0f}% of steps {what} (experts {100 * log:.0f}%)")
    return "; ".join(flags)
