"""An ``nn.GRU`` forward pass over a sequence whose Hessian-vector products cost O(T), bitwise ATen's CPU forward.

RecurrentTRPO's Fisher-vector products differentiate the mean KL twice through the GRU. ATen's CPU GRU stacks its T step
outputs with ``at::stack``, whose backward, recorded with ``create_graph=True``, is one ``select`` per step; the second
backward of each ``select`` writes its slice into a zero tensor of the whole (T, batch, hidden) output and autograd sums
the T full-size tensors: O(T²) memory traffic, a large share of each product at the paper's sequence lengths
(``benchmarks/results/psgail_iteration/psgail_iteration_exact.json``). :func:`gru_sequence` runs the same cell
operations as ATen's CPU loop (``aten/src/ATen/native/RNN.cpp``: ``FullLayer`` with the input projections computed for
the whole sequence, ``GRUCell`` with its in-place gate updates), in the same order, and stacks the steps with
:class:`_StackSteps`, whose backward is one ``unbind`` (second backward: one ``stack``). The outputs, the gradients and
the Hessian-vector products are the same bits (``tests/trpo_recurrent/test_gru_sequence.py``).
"""

from __future__ import annotations

from typing import Any

import torch as th
import torch.nn.functional as F
from torch import nn

#: Use the step loop where it applies (see :func:`gru_sequence`); False: always ``nn.GRU`` (for the tests).
USE_STEP_LOOP = True


class _StackSteps(th.autograd.Function):
    """``th.stack(steps)`` along a new first dimension, with ``unbind`` as its backward (twice differentiable)."""

    @staticmethod
    def forward(ctx: Any, *steps: th.Tensor) -> th.Tensor:
        return th.stack(steps)

    @staticmethod
    def backward(ctx: Any, grad: th.Tensor) -> tuple[th.Tensor, ...]:
        return grad.unbind(0)


def _step_loop_applies(gru: nn.Module, inputs: th.Tensor) -> bool:
    """Whether :func:`gru_sequence` may replace ``gru(inputs, hidden)`` by the step loop, bit for bit."""
    return (
        USE_STEP_LOOP
        and type(gru) is nn.GRU
        and th.is_grad_enabled()  # without a graph ATen's C++ loop is faster and the same bits
        and inputs.device.type == "cpu"
        and inputs.dim() == 3
        and inputs.shape[0] > 1
        and gru.bias
        and not gru.bidirectional
        and not gru.batch_first
        and (gru.dropout == 0 or not gru.training)
        and not th.is_autocast_enabled("cpu")
    )


def gru_sequence(gru: nn.Module, inputs: th.Tensor, hidden: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
    """``gru(inputs, hidden)``, through the step loop of the module docstring where that gives the same bits.

    The loop is used for a plain ``nn.GRU`` (with biases, one direction, time-major, no dropout between layers) on
    CPU while autograd records a graph; otherwise the module itself is called.

    :param gru: the GRU module
    :param inputs: (seq_len, batch, input_size) time-major inputs
    :param hidden: (num_layers, batch, hidden_size) initial state
    :return: the (seq_len, batch, hidden_size) outputs of the last layer and the (num_layers, batch, hidden_size)
        final states, as ``nn.GRU`` returns them
    """
    if not _step_loop_applies(gru, inputs):
        return gru(inputs, hidden)
    assert isinstance(gru, nn.GRU)
    weights: list[th.Tensor] = gru._flat_weights  # type: ignore[assignment]  # all present: bias=True
    layer_input = inputs
    final = []
    for layer, state in enumerate(hidden.unbind(0)):
        w_ih, w_hh, b_ih, b_hh = weights[4 * layer : 4 * layer + 4]
        # ATen's FullLayer on CPU: every input projection at once, then GRUCell(pre_compute_input=True) per step.
        projected = F.linear(layer_input, w_ih, b_ih)  # (seq_len, batch, 3 * hidden_size)
        steps = []
        for step_input in projected.unbind(0):
            input_gates = step_input.unsafe_chunk(3, 1)
            hidden_gates = F.linear(state, w_hh, b_hh).unsafe_chunk(3, 1)
            reset_gate = hidden_gates[0].add_(input_gates[0]).sigmoid_()
            update_gate = hidden_gates[1].add_(input_gates[1]).sigmoid_()
            new_gate = input_gates[2].add(hidden_gates[2].mul_(reset_gate)).tanh_()
            state = (state - new_gate).mul_(update_gate).add_(new_gate)
            steps.append(state)
        layer_input = _StackSteps.apply(*steps)  # (seq_len, batch, hidden_size)
        final.append(state)
    return layer_input, th.stack(final, 0)
