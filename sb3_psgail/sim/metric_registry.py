"""The one registry of evaluation metrics: per-step metrics of simulator states and rollout metrics of the DataFrame.

Two kinds of metric share one name space (a name is a DataFrame column or a summary key, so it must be unique):

- **step** metrics (:class:`~sb3_psgail.sim.step_metrics.StepMetric`) give one value per vehicle per step; every one
  registered with ``column=True`` (the default) is a column of :func:`~sb3_psgail.evaluation.evaluate`'s DataFrame,
  and ``logged_<name>`` is the same metric on the replay of the log;
- **rollout** metrics (:class:`DataFrameMetric`) are computed from that DataFrame; those registered with
  ``summary=True`` give one number each, which :func:`~sb3_psgail.evaluation.summarize` writes to the result's
  ``rates`` (and, when they take ``logged=True``, ``expert_rates``), ``rates.csv`` and
  :func:`~sb3_psgail.evaluation.logger_summary` to ``eval/<name>``.

A new metric is one call, :func:`register_metric`; ``rate="<name>"`` also registers the fraction of steps on which a
boolean step metric is True, as a summary metric::

    @register_metric(rate="speeding_rate")
    class SpeedingMetric(StepMetric):
        name = "is_speeding"

        def compute(self, sim, state, obs):
            return MetricResult(state.speed[obs.vehicles] > 30.0, np.ones(len(obs.vehicles), dtype=bool))

:data:`~sb3_psgail.sim.step_metrics.STEP_METRICS`, :data:`~sb3_psgail.evaluation.metrics.METRICS` and
:data:`~sb3_psgail.evaluation.rollout.ROLLOUT_METRICS` are read-only views of this registry, in registration order.
The module needs neither pandas nor the simulator (a DataFrame is only read through ``columns``, ``len`` and ``[]``).
"""

from __future__ import annotations

import abc
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar, Literal, TypeVar, overload

if TYPE_CHECKING:
    import pandas as pd

MetricKind = Literal["step", "rollout"]
_KINDS: tuple[str, ...] = ("step", "rollout")


@dataclass(frozen=True)
class MetricEntry:
    """One registered metric.

    :param name: the registry key (a DataFrame column for step metrics, a summary key for rollout ones)
    :param metric_class: the class; built with a :class:`~sb3_psgail.sim.config.MetricsConfig` (step) or the
        metric's own keyword arguments (rollout)
    :param kind: ``"step"`` or ``"rollout"``
    :param column: step metrics only: recorded by ``evaluate`` as a column (and ``logged_<name>``)
    :param summary: rollout metrics only: a scalar of the summaries (``rates``, ``eval/<name>``)
    """

    name: str
    metric_class: type
    kind: MetricKind
    column: bool = False
    summary: bool = False


_ENTRIES: dict[str, MetricEntry] = {}


def require_columns(df: pd.DataFrame, columns: Sequence[str], what: str) -> None:
    """Raise a ValueError naming the columns ``what`` needs that ``df`` lacks."""
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise ValueError(f"{what} needs columns {missing} (a DataFrame from sb3_psgail.evaluation.evaluate)")
    if len(df) == 0:
        raise ValueError(f"{what}: the DataFrame is empty")


class DataFrameMetric(abc.ABC):
    """A metric of the rollout DataFrame."""

    #: registry key
    name: ClassVar[str]
    #: registry kind (see :class:`MetricEntry`)
    metric_kind: ClassVar[MetricKind] = "rollout"
    #: whether the constructor takes ``logged=True`` (the same metric of the log, for ``expert_rates``)
    has_logged: ClassVar[bool] = False

    @abc.abstractmethod
    def compute(self, df: pd.DataFrame) -> Any:
        """The metric's value on the rows of ``df``."""


class RateMetric(DataFrameMetric):
    """Fraction of the rows (controlled-vehicle steps) where a boolean column is True.

    :param logged: rate of the logged vehicles (``logged_*`` column) instead: the expert's rate on the same instances
    """

    #: the boolean column (a step metric's name)
    column: ClassVar[str]
    has_logged = True

    def __init__(self, logged: bool = False) -> None:
        self.logged = logged

    def compute(self, df: pd.DataFrame) -> float:
        col = f"logged_{self.column}" if self.logged else self.column
        require_columns(df, [col], self.name)
        return float(df[col].to_numpy(dtype=bool).mean())


_C = TypeVar("_C", bound=type)


def _kind_of(cls: Any) -> MetricKind:
    if not isinstance(cls, type):
        raise TypeError(f"register_metric: metric_class must be a class, got {cls!r}")
    kind = getattr(cls, "metric_kind", None)
    if kind not in _KINDS:
        raise TypeError(
            f"register_metric: {cls.__name__} is neither a StepMetric nor a DataFrameMetric (metric_kind={kind!r}; "
            f"expected one of {_KINDS})"
        )
    name = getattr(cls, "name", None)
    if not isinstance(name, str) or not name.isidentifier():
        raise ValueError(f"register_metric: {cls.__name__}.name must be an identifier string, got {name!r}")
    if not callable(getattr(cls, "compute", None)):
        raise TypeError(f"register_metric: {cls.__name__} has no compute() method")
    return kind  # type: ignore[no-any-return]


def _add(entry: MetricEntry) -> None:
    old = _ENTRIES.get(entry.name)
    if old is not None and old != entry:
        raise ValueError(
            f"a metric named {entry.name!r} is already registered ({old.metric_class.__name__}, {old.kind}); "
            "unregister_metric() it first or choose another name"
        )
    _ENTRIES[entry.name] = entry


@overload
def register_metric(metric_class: _C, *, column: bool = True, summary: bool | None = None, rate: str | None = None) -> _C: ...
@overload
def register_metric(
    metric_class: None = None, *, column: bool = True, summary: bool | None = None, rate: str | None = None
) -> Callable[[_C], _C]: ...
def register_metric(
    metric_class: _C | None = None, *, column: bool = True, summary: bool | None = None, rate: str | None = None
) -> _C | Callable[[_C], _C]:
    """Add a metric to the registry (also a class decorator, with or without arguments).

    Registering the same class again with the same options does nothing; another class under a taken name is an error.

    :param metric_class: a :class:`~sb3_psgail.sim.step_metrics.StepMetric` or :class:`DataFrameMetric` subclass with
        a ``name``
    :param column: step metrics: record it in ``evaluate``'s DataFrame (False: only by name, e.g. ``log_divergence``)
    :param summary: rollout metrics: report its (scalar) value in the summaries; default True for a
        :class:`RateMetric`, else False
    :param rate: step metrics with boolean values: also register the fraction of steps on which it is True, as a
        summary :class:`RateMetric` of this name
    :return: the class
    """

    def add(cls: _C) -> _C:
        kind = _kind_of(cls)
        name: str = getattr(cls, "name")  # noqa: B009 (checked by _kind_of)
        if kind == "step":
            if summary:
                raise ValueError(f"register_metric: summary=True is for rollout metrics; {cls.__name__} is a step metric")
            if rate is not None and (not isinstance(rate, str) or not rate.isidentifier()):
                raise ValueError(f"register_metric: rate must be an identifier string, got {rate!r}")
            taken = _ENTRIES.get(rate) if rate is not None else None
            if taken is not None and getattr(taken.metric_class, "column", None) != name:
                raise ValueError(
                    f"register_metric: rate={rate!r} is already registered ({taken.metric_class.__name__}, {taken.kind})"
                )
            _add(MetricEntry(name, cls, "step", column=bool(column)))
            if rate is not None and rate not in _ENTRIES:
                doc = f"Fraction of steps on which ``{name}`` is True (registered with ``rate=`` by {cls.__name__})."
                rate_cls = type(f"{cls.__name__}Rate", (RateMetric,), {"name": rate, "column": name, "__doc__": doc})
                _add(MetricEntry(rate, rate_cls, "rollout", summary=True))
        else:
            if rate is not None:
                raise ValueError(f"register_metric: rate= is for step metrics; {cls.__name__} is a rollout metric")
            is_summary = issubclass(cls, RateMetric) if summary is None else bool(summary)
            _add(MetricEntry(name, cls, "rollout", summary=is_summary))
        return cls

    return add if metric_class is None else add(metric_class)


def unregister_metric(name: str) -> MetricEntry:
    """Remove a metric (and nothing else: a rate registered with it is a metric of its own name).

    :param name: its registry key
    :return: the entry removed
    """
    if name not in _ENTRIES:
        raise ValueError(f"unknown metric {name!r}; known: {sorted(_ENTRIES)}")
    return _ENTRIES.pop(name)


def metric_entries(kind: MetricKind | None = None) -> tuple[MetricEntry, ...]:
    """Registered metrics in registration order, all or of one kind."""
    if kind is not None and kind not in _KINDS:
        raise ValueError(f"kind must be one of {_KINDS} or None, got {kind!r}")
    return tuple(e for e in _ENTRIES.values() if kind is None or e.kind == kind)


def get_metric_class(name: str, kind: MetricKind) -> type:
    """The class registered under ``name`` as a metric of ``kind`` (ValueError naming the known ones otherwise)."""
    entry = _ENTRIES.get(name)
    if entry is None or entry.kind != kind:
        label = "step metric" if kind == "step" else "metric"
        raise ValueError(f"unknown {label} {name!r}; known: {sorted(e.name for e in metric_entries(kind))}")
    return entry.metric_class


def column_metric_names() -> tuple[str, ...]:
    """Step metrics recorded as columns of ``evaluate``'s DataFrame, in registration order."""
    return tuple(e.name for e in _ENTRIES.values() if e.kind == "step" and e.column)


def summary_metric_names() -> tuple[str, ...]:
    """Rollout metrics reported as scalars in the summaries, in registration order."""
    return tuple(e.name for e in _ENTRIES.values() if e.kind == "rollout" and e.summary)


class MetricClassView(Mapping[str, type]):
    """Read-only name -> class view of the registry's metrics of one kind (always current)."""

    def __init__(self, kind: MetricKind) -> None:
        self._kind = kind

    def __getitem__(self, name: str) -> type:
        entry = _ENTRIES.get(name)
        if entry is None or entry.kind != self._kind:
            raise KeyError(name)
        return entry.metric_class

    def __iter__(self) -> Iterator[str]:
        return iter([e.name for e in metric_entries(self._kind)])

    def __len__(self) -> int:
        return len(metric_entries(self._kind))

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self._kind!r}: {list(self)})"


class MetricNamesView(Sequence[str]):
    """Read-only, always current sequence of metric names (compares equal to a tuple of the same names).

    :param names: the function listing them
    """

    def __init__(self, names: Callable[[], tuple[str, ...]]) -> None:
        self._names = names

    @overload
    def __getitem__(self, index: int) -> str: ...
    @overload
    def __getitem__(self, index: slice) -> tuple[str, ...]: ...
    def __getitem__(self, index: int | slice) -> str | tuple[str, ...]:
        return self._names()[index]

    def __len__(self) -> int:
        return len(self._names())

    def __iter__(self) -> Iterator[str]:
        return iter(self._names())

    def __eq__(self, other: object) -> bool:
        if isinstance(other, (MetricNamesView, tuple, list)):
            return tuple(self) == tuple(other)
        return NotImplemented

    def __hash__(self) -> int:
        return hash(tuple(self))

    def __repr__(self) -> str:
        return repr(self._names())
