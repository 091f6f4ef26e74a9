"""Small array helpers shared by the simulator modules."""

from __future__ import annotations

import numpy as np


def wrap_angle(angle: np.ndarray | float) -> np.ndarray:
    """Wrap angles to [-pi, pi).

    :param angle: (...,) angles. Units: rad
    :return: (...,) wrapped angles. Units: rad
    """
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def group_table(group: np.ndarray, mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Members of each group, padded into a dense table.

    :param group: (n,) non-negative int group id of every item
    :param mask: (n,) bool, items to include (default all)
    :return: ``table`` (num_groups, max_members) item indices, -1 padded, where ``num_groups = group.max() + 1``,
        and ``counts`` (num_groups,) members per group
    """
    group = np.asarray(group, dtype=np.int64)
    idx = np.arange(len(group)) if mask is None else np.flatnonzero(mask)
    num_groups = int(group.max()) + 1 if len(group) else 0
    g = group[idx]
    order = np.argsort(g, kind="stable")
    idx, g = idx[order], g[order]
    counts = np.bincount(g, minlength=num_groups)
    width = max(int(counts.max()) if len(counts) else 0, 1)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    col = np.arange(len(idx)) - starts[g]
    table = np.full((num_groups, width), -1, dtype=np.int64)
    table[g, col] = idx
    return table, counts
