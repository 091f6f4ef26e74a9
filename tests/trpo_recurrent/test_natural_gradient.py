"""Natural-gradient machinery of RecurrentTRPO: conjugate gradient and Fisher-vector products."""

import copy
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces
from sb3_contrib.common.utils import conjugate_gradient_solver, flat_grad
from stable_baselines3.common.distributions import CategoricalDistribution, DiagGaussianDistribution
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_psgail.trpo_recurrent import RecurrentTRPO
from sb3_psgail.common.recurrent.parameters import actor_parameters


class TwoDimActionEnv(gym.Env):
    """Random observations, 2-D actions, episodes of 5 steps."""

    observation_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
    action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self._t = 0
        return self.observation_space.sample(), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        self._t += 1
        return self.observation_space.sample(), float(-np.sum(action**2)), self._t >= 5, False, {}


def tiny_model(**kwargs: Any) -> RecurrentTRPO:
    return RecurrentTRPO(
        "MlpGruPolicy",
        DummyVecEnv([TwoDimActionEnv, TwoDimActionEnv]),
        n_steps=8,
        batch_size=16,
        seed=0,
        policy_kwargs={"gru_hidden_size": 3, "net_arch": {"pi": [4], "vf": [4]}, "ortho_init": False, "log_std_init": -0.3},
        **kwargs,
    )


def test_conjugate_gradient_solves_spd_system() -> None:
    rng = np.random.default_rng(0)
    q, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    matrix = th.as_tensor(q @ np.diag([1.0, 1.5, 2.0, 4.0, 7.0, 10.0]) @ q.T)
    rhs = th.as_tensor(rng.normal(size=6))
    # CG is exact after n iterations on an n-dimensional SPD system
    solution = conjugate_gradient_solver(lambda vector: matrix @ vector, rhs, max_iter=6, residual_tol=1e-20)
    np.testing.assert_allclose(solution.numpy(), np.linalg.solve(matrix.numpy(), rhs.numpy()), atol=1e-8)


def _jacobian(output: th.Tensor, params: list[th.nn.Parameter]) -> th.Tensor:
    """(output.numel(), n_params) Jacobian, one autograd pass per output entry."""
    rows = []
    for entry in output.reshape(-1):
        grads = th.autograd.grad(entry, params, retain_graph=True, allow_unused=True)
        rows.append(th.cat([(th.zeros_like(p) if g is None else g).reshape(-1) for g, p in zip(grads, params, strict=True)]))
    return th.stack(rows)


def test_fisher_vector_product_matches_explicit_fisher() -> None:
    model = tiny_model(cg_damping=0.05)
    policy = model.policy
    gen = th.Generator().manual_seed(1)
    n_seq, length = 2, 4
    observations = th.randn(n_seq * length, 2, generator=gen)
    states = th.randn(1, n_seq, 3, generator=gen)
    starts = th.tensor([1.0, 0, 1, 0, 0, 0, 1, 0])  # a reset inside each sequence
    mask = th.tensor([True, True, True, True, True, True, False, False])  # the last two steps are padding
    params = actor_parameters(policy)

    def distribution() -> Any:
        return policy.get_distribution(observations, (states, th.zeros_like(states)), starts)[0]

    # Fisher-vector product exactly as RecurrentTRPO builds it: Hessian of the masked mean KL at the old policy
    with th.no_grad():
        old = copy.copy(distribution())
    new = distribution()
    kl = RecurrentTRPO._mean_kl(old, new, mask)
    kl_gradient = flat_grad(kl, params, create_graph=True, retain_graph=True)

    # Explicit Fisher of a diagonal Gaussian in (mean, log std) coordinates: diag(1 / std^2, 2), averaged over real steps
    mean, log_std = new.distribution.mean[mask], new.distribution.stddev.log()[mask]
    jac_mean, jac_log_std = _jacobian(mean, params), _jacobian(log_std, params)
    weights = (1.0 / new.distribution.stddev[mask] ** 2).reshape(-1, 1)
    fisher = (jac_mean.T @ (weights * jac_mean) + 2.0 * jac_log_std.T @ jac_log_std) / int(mask.sum())

    assert fisher.shape == (kl_gradient.numel(), kl_gradient.numel())
    for _ in range(3):
        vector = th.randn(kl_gradient.numel(), generator=gen)
        product = model.fisher_vector_product(params, kl_gradient, vector) - model.cg_damping * vector
        th.testing.assert_close(product, fisher @ vector, atol=1e-5, rtol=1e-4)


def test_train_uses_cg_max_steps_fisher_products() -> None:
    model = tiny_model(cg_max_steps=3)
    calls = []
    original = model.fisher_vector_product

    def counting(*args: Any, **kwargs: Any) -> th.Tensor:
        calls.append(1)
        return original(*args, **kwargs)

    model.fisher_vector_product = counting  # type: ignore[method-assign]
    model.learn(16)
    # CG: one product for the initial residual and one per iteration; then one for the step length
    assert len(calls) == 3 + 2


def test_kl_is_summed_over_action_dimensions() -> None:
    old = DiagGaussianDistribution(2).proba_distribution(th.zeros(5, 2), th.zeros(2))
    new = DiagGaussianDistribution(2).proba_distribution(th.ones(5, 2), th.zeros(2))
    mask = th.tensor([True, True, True, False, False])
    # Unit variances and a unit mean shift: 0.5 per dimension, two dimensions (contrib's TRPO would report 0.5)
    th.testing.assert_close(RecurrentTRPO._mean_kl(old, new, mask), th.tensor(1.0))
    old_c = CategoricalDistribution(3).proba_distribution(th.zeros(5, 3))
    new_c = CategoricalDistribution(3).proba_distribution(th.tensor([[1.0, 0.0, 0.0]]).repeat(5, 1))
    expected = th.distributions.kl_divergence(old_c.distribution, new_c.distribution)[0]
    th.testing.assert_close(RecurrentTRPO._mean_kl(old_c, new_c, mask), expected)
