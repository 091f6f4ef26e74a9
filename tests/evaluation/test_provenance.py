"""Every result JSON the library writes records where it was computed: CPU, library builds, threads, kernel path."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch as th

from sb3_psgail.evaluation import ConstantVelocityDriver, evaluate, load_results, save_results, save_rollouts, summarize
from sb3_psgail.evaluation.provenance import provenance
from sb3_psgail.sim.simulator import Simulator


def check(record: dict, kernels_env: str) -> None:
    assert record["cpu"] and isinstance(record["cpu_flags"], list)
    assert record["libraries"]["torch"] == th.__version__.split("+")[0] or record["libraries"]["torch"] == th.__version__
    assert record["libraries"]["sb3-psgail"] is not None and record["libraries"]["stable-baselines3"] is not None
    assert record["torch_threads"] == th.get_num_threads()
    assert record["kernels"]["env"] == kernels_env and record["kernels"]["active"] in ("numba", "numpy")


@pytest.mark.parametrize("kernels", ["numpy", "auto"])
def test_results_and_rollouts_record_their_provenance(kernels, straight_sim: Simulator, tmp_path: Path, monkeypatch):
    monkeypatch.setenv("SB3_PSGAIL_KERNELS", kernels)
    df = evaluate(ConstantVelocityDriver(), simulator=straight_sim, n_rollouts=2, horizon=10)
    save_results(summarize(df), tmp_path)
    check(json.loads((tmp_path / "results.json").read_text())["provenance"], kernels)
    assert len(load_results(tmp_path)) == 1  # readers ignore the record
    sidecar = save_rollouts(df, tmp_path / "rows.csv").with_suffix(".json")
    check(json.loads(sidecar.read_text())["provenance"], kernels)
    if kernels == "numpy":
        assert provenance()["kernels"]["active"] == "numpy"
