"""StepBatch: one step of a block of slots with its infos as columns, rebuilt into SB3's list of dicts only at the edge.

A :class:`~sb3_psgail.envs.vec_env.DrivingVecEnv` computes every info value as a whole array over its slots. The
multi-worker envs send those arrays from the workers as they are (one pickled buffer per column instead of one dict
per slot, which cuts the worker's part of moving a step by an order of magnitude at 1 000 slots:
``benchmarks/results/ray_throughput/``), and the one process that hands the step to SB3 turns them into
the list of dicts of the VecEnv API once (:meth:`StepBatch.infos`).
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import numpy as np


class StepBatch(NamedTuple):
    """One step of ``n`` slots (a worker's share, or the whole env), infos as columns."""

    observation: np.ndarray
    """(n, 66) float32 observations after the step (after the automatic reset of the done slots)."""
    reward: np.ndarray
    """(n,) float32 rewards."""
    done: np.ndarray
    """(n,) bool: the slot's episode ended at this step."""
    columns: dict[str, np.ndarray]
    """Info key -> (n,) array (or (n, d) for a tuple per slot), in the key order of the info dicts."""
    terminal_observation: np.ndarray
    """(n_done, 66) float32: the last observation of each done slot, in slot order."""
    truncated: np.ndarray
    """(n_done,) bool: ``TimeLimit.truncated`` of each done slot (the episode was cut, not ended)."""
    num_instances: int
    """Instances of the block (so that a concatenation can number instances across blocks)."""

    @property
    def num_slots(self) -> int:
        return len(self.done)

    def with_instance_offset(self, offset: int) -> StepBatch:
        """The same batch with ``scene_index`` numbered from ``offset`` (a new array: the old may be read-only)."""
        if offset == 0 or "scene_index" not in self.columns:
            return self
        return self._replace(columns={**self.columns, "scene_index": self.columns["scene_index"] + offset})

    def infos(self) -> list[dict[str, Any]]:
        """SB3's list of info dicts, with ``terminal_observation`` and ``TimeLimit.truncated`` in the done slots.

        :return: (n,) dicts; a column of shape (n, d) gives one tuple per slot
        """
        if self.columns:
            # whole columns through tolist() once (Python scalars; an (n, d) column as its d component lists), then one
            # generated loop or comprehension (not a helper per column: this runs every step)
            keys = tuple(self.columns)
            frozen = tuple(_is_frozen(c) for c in self.columns.values())
            widths: list[int | None] = []
            values: list[list[Any]] = []
            for column, fixed in zip(self.columns.values(), frozen, strict=True):
                if fixed:
                    continue
                if column.ndim == 2:
                    widths.append(column.shape[1])
                    values += column.T.tolist()
                else:
                    widths.append(None)
                    values.append(column.tolist())
            if any(frozen):
                # the frozen columns (the slots' identity, the same arrays from one re-pack to the next) sit in per-slot
                # templates: copying one and setting the rest beats building each dict from all its items
                changing = tuple(k for k, f in zip(keys, frozen, strict=True) if not f)
                templates = _templates(self.columns, frozen, len(self.done))
                infos = _rows_filler(changing, tuple(widths))(templates, *values)
            else:
                infos = _rows_maker(keys, tuple(widths))(len(self.done), *values)
        else:
            infos = [{} for _ in self.done]
        if self.done.any():
            for row, i in enumerate(np.flatnonzero(self.done).tolist()):
                infos[i]["terminal_observation"] = self.terminal_observation[row]
                infos[i]["TimeLimit.truncated"] = bool(self.truncated[row])
        return infos

    def unpack(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        """``(obs, rewards, dones, infos)`` as :meth:`VecEnv.step_wait` returns them."""
        return self.observation, self.reward, self.done, self.infos()


def _is_frozen(column: np.ndarray) -> bool:
    """A read-only (n,) column that owns its data: nobody can change it while a cache holds it."""
    return column.ndim == 1 and not column.flags.writeable and column.base is None and column.flags.owndata


#: (keys, ids of the frozen columns) -> (those columns, the templates): a handful of sets of slots at once at most
_TEMPLATES: dict[tuple[Any, ...], tuple[tuple[np.ndarray, ...], list[dict[str, Any]]]] = {}


def _templates(columns: dict[str, np.ndarray], frozen: tuple[bool, ...], n: int) -> list[dict[str, Any]]:
    """Per slot, a dict of every key in column order: the frozen columns' values, None for the others (to be set).

    Built once per set of frozen arrays (the columns are held, so their ids cannot be reused while cached).
    """
    fixed = tuple(c for c, f in zip(columns.values(), frozen, strict=True) if f)
    key = (n, tuple(columns), frozen, tuple(id(c) for c in fixed))
    hit = _TEMPLATES.get(key)
    if hit is not None and all(a is b for a, b in zip(hit[0], fixed, strict=True)):
        return hit[1]
    names = list(columns)
    for name, column, f in zip(names, columns.values(), frozen, strict=True):
        if f and len(column) != n:
            raise ValueError(f"info column {name!r} has {len(column)} rows, not one per slot ({n})")
    lists = {k: c.tolist() for (k, c), f in zip(columns.items(), frozen, strict=True) if f}
    templates = []
    for i in range(n):
        row = dict.fromkeys(names)
        for k, values in lists.items():
            row[k] = values[i]
        templates.append(row)
    if len(_TEMPLATES) >= 16:
        _TEMPLATES.clear()
    _TEMPLATES[key] = (fixed, templates)
    return templates


@functools.lru_cache(maxsize=16)
def _rows_filler(keys: tuple[str, ...], widths: tuple[int | None, ...]) -> Callable[..., list[dict[str, Any]]]:
    """Like :func:`_rows_maker`, from per-slot templates: copy each and set ``keys`` from the columns' lists.

    ``_rows_filler(("a", "p"), (None, 2))(templates, c0, c1_0, c1_1)`` returns, per slot, ``templates[i].copy()``
    with ``"a"`` set to ``c0[i]`` and ``"p"`` to ``(c1_0[i], c1_1[i])``; the keys keep the templates' order.
    """
    if not all(isinstance(k, str) for k in keys):
        raise TypeError(f"info keys must be strings, got {keys!r}")
    lists, values, sets = [], [], []
    for i, (key, width) in enumerate(zip(keys, widths, strict=True)):
        if width is None:
            lists.append(f"c{i}")
            values.append(f"v{i}")
            sets.append(f"d[{key!r}] = v{i}")
        else:
            parts = [f"v{i}_{j}" for j in range(width)]
            lists += [f"c{i}_{j}" for j in range(width)]
            values += parts
            sets.append(f"d[{key!r}] = ({''.join(p + ',' for p in parts)})")
    source = (
        f"def fill(templates{''.join(', ' + c for c in lists)}):\n"
        "    out = []\n"
        "    append = out.append\n"
        + (  # zip() of the templates alone would give 1-tuples
            f"    for t, {', '.join(values)} in zip(templates, {', '.join(lists)}, strict=True):\n"
            if lists
            else "    for t in templates:\n"
        )
        + "        d = t.copy()\n"
        + "".join(f"        {line}\n" for line in sets)
        + "        append(d)\n"
        "    return out\n"
    )
    namespace: dict[str, Any] = {}
    exec(source, namespace)  # only repr()-quoted string keys and generated names reach the source
    return namespace["fill"]  # type: ignore[no-any-return]


@functools.lru_cache(maxsize=16)
def _rows_maker(keys: tuple[str, ...], widths: tuple[int | None, ...]) -> Callable[..., list[dict[str, Any]]]:
    """A function from the slot count and the columns' lists to the list of dicts: one comprehension of dict displays.

    ``_rows_maker(("a", "p"), (None, 2))`` is ``lambda n, c0, c1_0, c1_1: [{'a': v0, 'p': (v1_0,v1_1,)} for v0,v1_0,
    v1_1, in zip(c0, c1_0, c1_1, strict=True)]``: a column of width None (an (n,) column) gives one value per slot, one of
    width d (an (n, d) column, passed as its d component lists) a d-tuple per slot. A dict display is faster than
    ``dict(zip(...))``, and one comprehension saves a function call per slot over mapping a dict-making lambda.
    """
    if not all(isinstance(k, str) for k in keys):
        raise TypeError(f"info keys must be strings, got {keys!r}")
    lists, values, items = [], [], []
    for i, (key, width) in enumerate(zip(keys, widths, strict=True)):
        if width is None:
            lists.append(f"c{i}")
            values.append(f"v{i}")
            items.append(f"{key!r}: v{i}")
        else:
            lists += [f"c{i}_{j}" for j in range(width)]
            parts = [f"v{i}_{j}" for j in range(width)]
            values += parts
            items.append(f"{key!r}: ({''.join(p + ',' for p in parts)})")
    params = ", ".join(["n", *lists])
    # (n, 0) columns alone carry no lists to zip: count the slots instead
    rows = f"{''.join(v + ',' for v in values)} in zip({', '.join(lists)}, strict=True)" if lists else "_ in range(n)"
    # only repr()-quoted string keys and generated names reach the source
    return eval(f"lambda {params}: [{{{', '.join(items)}}} for {rows}]")  # type: ignore[no-any-return]


def merge(batches: Sequence[StepBatch]) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
    """``(obs, rewards, dones, infos)`` of consecutive blocks as one VecEnv step, instances numbered across blocks.

    :param batches: the blocks in slot order (block 0's slots first); they may carry different info keys (a restarted
        Ray worker's slots carry only ``actor_restarted``)
    """
    offset, infos = 0, []
    for b in batches:
        if not b.terminal_observation.flags.writeable:  # a zero-copy view of a transport's buffer
            b = b._replace(terminal_observation=b.terminal_observation.copy())
        infos += b.with_instance_offset(offset).infos()
        offset += b.num_instances
    # concatenating copies: the arrays handed on are writable even where a transport returned read-only views
    obs = np.concatenate([b.observation for b in batches]).astype(np.float32, copy=False)
    rewards = np.concatenate([b.reward for b in batches]).astype(np.float32, copy=False)
    dones = np.concatenate([b.done for b in batches]).astype(bool, copy=False)
    return obs, rewards, dones, infos
