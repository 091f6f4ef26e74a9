"""The GRU step loop of ``common/recurrent/gru.py`` is bitwise ``nn.GRU``: outputs, gradients, Hessian-vector products,
and whole RecurrentTRPO iterations."""

from __future__ import annotations

from typing import Any

import pytest
import torch as th
from stable_baselines3.common.env_util import make_vec_env
from torch import nn

from sb3_psgail.common.recurrent import gru as gru_module
from sb3_psgail.common.recurrent.gru import _step_loop_applies, gru_sequence
from sb3_psgail.trpo_recurrent import RecurrentTRPO


def _derivatives(gru: nn.GRU, x: th.Tensor, h0: th.Tensor, vector: th.Tensor, step_loop: bool) -> list[th.Tensor]:
    """Outputs, final state, gradient and a Hessian-vector product of a smooth loss of the outputs."""
    output, final = gru_sequence(gru, x, h0) if step_loop else gru(x, h0)
    loss = (output.tanh() ** 2).sum() / 1000 + final.pow(2).sum()
    params = list(gru.parameters())
    grads = th.autograd.grad(loss, params, create_graph=True)
    flat = th.cat([g.reshape(-1) for g in grads])
    hvp = th.autograd.grad(th.dot(flat, vector), params)
    return [output, final, flat, th.cat([h.reshape(-1) for h in hvp])]


@pytest.mark.parametrize("num_layers", [1, 2], ids=["one_layer", "two_layers"])
@pytest.mark.parametrize("seq_len", [2, 37], ids=["short", "long"])
def test_step_loop_is_bitwise_nn_gru(num_layers: int, seq_len: int) -> None:
    th.manual_seed(0)
    gru = nn.GRU(7, 16, num_layers=num_layers)
    x, h0 = th.randn(seq_len, 5, 7), th.randn(num_layers, 5, 16)
    vector = th.randn(sum(p.numel() for p in gru.parameters()))
    assert _step_loop_applies(gru, x)
    got = _derivatives(gru, x, h0, vector, step_loop=True)
    expected = _derivatives(gru, x, h0, vector, step_loop=False)
    for name, a, b in zip(["output", "final_state", "gradient", "hessian_vector"], got, expected, strict=True):
        assert th.equal(a, b), name
    assert got[3].abs().sum() > 0  # the product is not trivially zero


@pytest.mark.parametrize(
    "gru_kwargs, grad, reason",
    [
        ({"bias": False}, True, "no biases"),
        ({"bidirectional": True}, True, "two directions"),
        ({"num_layers": 2, "dropout": 0.5}, True, "dropout between layers"),
        ({}, False, "no graph recorded"),
    ],
)
def test_other_grus_call_the_module(gru_kwargs: dict[str, Any], grad: bool, reason: str) -> None:
    gru = nn.GRU(3, 4, **gru_kwargs)
    x = th.randn(6, 2, 3)
    h0 = th.zeros(gru.num_layers * (2 if gru.bidirectional else 1), 2, 4)
    with th.set_grad_enabled(grad):
        assert not _step_loop_applies(gru, x), reason
        got, final = gru_sequence(gru, x, h0)
        expected, expected_final = gru(x, h0)
    if gru.dropout == 0:
        assert th.equal(got, expected) and th.equal(final, expected_final)


def _model() -> RecurrentTRPO:
    # episodes of 200 steps end inside the rollouts: the GRU runs in several stretches per sequence
    env = make_vec_env("Pendulum-v1", n_envs=3, seed=0)
    return RecurrentTRPO("MlpGruPolicy", env, n_steps=90, batch_size=90, seed=0, target_kl=0.05)


def _trained_parameters(monkeypatch: pytest.MonkeyPatch, step_loop: bool) -> list[th.Tensor]:
    monkeypatch.setattr(gru_module, "USE_STEP_LOOP", step_loop)
    loops: list[bool] = []

    def recording(gru: nn.Module, inputs: th.Tensor) -> bool:
        loops.append(_step_loop_applies(gru, inputs))
        return loops[-1]

    monkeypatch.setattr(gru_module, "_step_loop_applies", recording)
    model = _model()
    model.learn(90 * 3 * 3)
    assert any(loops) == step_loop  # the trust-region steps really ran through the loop (or never did)
    return [p.detach().clone() for p in model.policy.parameters()]


def test_trpo_iterations_are_bitwise_the_module_path(monkeypatch: pytest.MonkeyPatch) -> None:
    initial = [p.detach().clone() for p in _model().policy.parameters()]
    got = _trained_parameters(monkeypatch, step_loop=True)
    expected = _trained_parameters(monkeypatch, step_loop=False)
    for a, b in zip(got, expected, strict=True):
        assert th.equal(a, b)
    assert any(not th.equal(a, b) for a, b in zip(got, initial, strict=True))  # training moved the policy
