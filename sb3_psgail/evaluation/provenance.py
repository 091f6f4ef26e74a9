"""Where a result was computed, recorded beside it: the host's CPU, the library builds, the thread counts and the
simulator's kernel path.

Training is bit-identical from run to run only on one host with the same builds, thread counts and kernels (see
``docs/reproducibility.rst``): across CPUs the float32 products differ in their last bits and adversarial training
amplifies that into another model. A result without these facts cannot be compared with a rerun.
"""

from __future__ import annotations

import os
import platform
from importlib import metadata
from typing import Any

#: distributions whose versions are recorded (absent ones are recorded as None)
LIBRARIES = ("sb3-psgail", "torch", "numpy", "stable-baselines3", "sb3-contrib", "gymnasium", "numba", "pandas", "scipy")

#: CPU features that change which float32 kernels torch and numpy run
_CPU_FLAGS = ("avx2", "fma", "avx512f", "avx512_bf16", "avx512_vnni", "amx_bf16", "amx_tile")

#: environment variables that size thread pools
THREAD_VARIABLES = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMBA_NUM_THREADS")


def cpu_model() -> tuple[str, list[str]]:
    """The CPU's model name and those of its features that pick float32 kernels (Linux's ``/proc/cpuinfo``; elsewhere
    ``platform.processor()`` and no features).

    :return: ``(model name, features)``
    """
    name = platform.processor() or platform.machine()
    flags: list[str] = []
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                key, _, value = line.partition(":")
                if key.strip() == "model name" and name == (platform.processor() or platform.machine()):
                    name = value.strip()
                elif key.strip() == "flags" and not flags:
                    present = set(value.split())
                    flags = [f for f in _CPU_FLAGS if f in present]
    except OSError:
        pass
    return name, flags


def library_versions() -> dict[str, str | None]:
    """The installed version of each of :data:`LIBRARIES` (None where it is not installed)."""
    found: dict[str, str | None] = {}
    for name in LIBRARIES:
        try:
            found[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            found[name] = None
    return found


def provenance(**extra: Any) -> dict[str, Any]:
    """What a result JSON records about where it was computed.

    :param extra: more entries (e.g. the command line of a benchmark)
    :return: host (platform, CPU model and features, CPU count), Python, library versions, torch's and the
        environment's thread counts, the kernel path asked for (``SB3_PSGAIL_KERNELS``) and the one in use
    """
    import torch as th

    from sb3_psgail.sim import kernels

    cpu, flags = cpu_model()
    info: dict[str, Any] = {
        "platform": platform.platform(),
        "cpu": cpu,
        "cpu_flags": flags,
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
        "libraries": library_versions(),
        "torch_threads": th.get_num_threads(),
        "torch_interop_threads": th.get_num_interop_threads(),
        "threads_env": {v: os.environ.get(v) for v in THREAD_VARIABLES},
        "kernels": {
            "env": os.environ.get(kernels.ENV_VAR),
            "requested": kernels.requested_backend(),
            "active": kernels.active_backend(),
        },
        **extra,
    }
    if hasattr(os, "sched_getaffinity"):
        info["cpus_usable"] = len(os.sched_getaffinity(0))
    return info
