"""Provenance shared by the benchmark scripts: the git state and what the machine is and how loaded it was."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def git(*args: str) -> str:
    """Output of a git command in the repository, or why it is unavailable."""
    try:
        return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError) as exc:
        return f"unavailable ({exc})"


def machine_info(**extra: Any) -> dict[str, Any]:
    """CPU (model and float32-relevant features), interpreter and library versions, thread settings, the kernel path
    (``SB3_PSGAIL_KERNELS``) and the load average now: the library's
    :func:`~sb3_psgail.evaluation.provenance.provenance`, plus the load.

    :param extra: more entries to record (e.g. library versions only one benchmark uses)
    """
    from sb3_psgail.evaluation.provenance import provenance

    info = provenance(**extra)
    info["numpy"] = np.__version__  # the key older result files have
    if hasattr(os, "getloadavg"):
        info["load_average_at_start"] = os.getloadavg()
    return info


def result_provenance(**extra: Any) -> dict[str, Any]:
    """What every benchmark result JSON records: the git state and :func:`machine_info`.

    :param extra: more entries for :func:`machine_info`
    """
    return {"commit": git("rev-parse", "HEAD"), "dirty": bool(git("status", "--porcelain")), "machine": machine_info(**extra)}
