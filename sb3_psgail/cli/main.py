"""The ``sb3-psgail`` command: train, evaluate, plot, render, simulate an ego in traffic, and inspect data.

This module holds the parser and the dispatch; ``train`` is in :mod:`sb3_psgail.cli.train`, loading the recordings
and ``data`` in :mod:`sb3_psgail.cli.data_commands`, ``evaluate`` / ``plot`` / ``render`` in
:mod:`sb3_psgail.cli.evaluation_commands`, ``simulate`` in :mod:`sb3_psgail.cli.simulate`.

``sb3-psgail train`` with no ``--data`` trains PS-GAIL on the embedded synthetic traffic and finishes in minutes;
``sb3-psgail <command> --help`` explains every option. Options may also come from ``--config file.yaml|.toml``.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import warnings
from collections.abc import Sequence
from typing import Any

from sb3_psgail.extras import MissingExtraError
from sb3_psgail.datatypes.errors import DataError
from sb3_psgail.cli.config import (
    ConfigError,
    DataArgs,
    EvaluateArgs,
    PlotArgs,
    RecipesArgs,
    RenderArgs,
    SimulateArgs,
    TrainArgs,
    add_arguments,
    build_args,
)
from sb3_psgail.cli.data_commands import _load, run_data
from sb3_psgail.cli.train import TrainingInterrupted, check_recipe_data, resume_args, run_train


COMMANDS: dict[str, type] = {
    "train": TrainArgs,
    "evaluate": EvaluateArgs,
    "plot": PlotArgs,
    "render": RenderArgs,
    "simulate": SimulateArgs,
    "data": DataArgs,
    "recipes": RecipesArgs,
}


#: variables that size the thread pools of numpy's BLAS and OpenMP in the processes this one starts
THREAD_VARIABLES = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")


def set_threads(n: int) -> None:
    """Use ``n`` torch threads in this process and ``n`` BLAS/OpenMP threads in the worker processes it starts.

    torch's default of one thread per core oversubscribes a small machine that runs anything else and makes training
    several times slower (``benchmarks/results/cli_train_time/``), so the CLI uses 1 unless told otherwise. In Python,
    call ``torch.set_num_threads(1)``.

    :param n: threads, >= 1
    """
    if n < 1:
        raise ValueError(f"--threads must be >= 1, got {n}")
    import torch

    torch.set_num_threads(n)
    for var in THREAD_VARIABLES:  # inherited by SubprocDrivingVecEnv / Ray workers started later
        os.environ[var] = str(n)


def run_evaluate(args: EvaluateArgs) -> None:
    from sb3_psgail.cli.evaluation_commands import evaluate_command

    evaluate_command(args, lambda data: _load(args, data))


def run_plot(args: PlotArgs) -> None:
    from sb3_psgail.cli.evaluation_commands import plot_command

    plot_command(args)


def run_render(args: RenderArgs) -> None:
    from sb3_psgail.cli.evaluation_commands import render_command

    render_command(args, lambda data: _load(args, data))


def run_simulate(args: SimulateArgs) -> None:
    from sb3_psgail.cli.simulate import simulate_command

    simulate_command(args, _load(args))


def run_recipes(args: RecipesArgs) -> None:
    from sb3_psgail.cli.recipes_command import recipes_command

    recipes_command(args)


RUNNERS = {
    "train": run_train,
    "evaluate": run_evaluate,
    "plot": run_plot,
    "render": run_render,
    "simulate": run_simulate,
    "data": run_data,
    "recipes": run_recipes,
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="sb3-psgail",
        description="PS-GAIL / GAIL driver models on NGSIM-style recordings. With no --data, every command uses the "
        "embedded synthetic highway traffic.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, cls in COMMANDS.items():
        p = sub.add_parser(name, help=(cls.__doc__ or "").strip().splitlines()[0], description=cls.__doc__)
        add_arguments(p, cls)
        p.add_argument("--debug", action="store_true", help="show tracebacks of errors, warnings in full, debug logging")
    return parser


def _one_line_warnings(message: Any, category: Any, filename: str, lineno: int, line: str | None = None) -> str:
    """Warnings of the CLI as one line each, without the source line Python shows by default."""
    return f"warning: {message}\n"


def _hint(message: str) -> str:
    """The flag that does what a library error message suggests in Python terms."""
    hints = {"short_tracks='drop'": "--short-tracks drop", "ignore_unknown=True": "--ignore-unknown"}
    found = [flag for text, flag in hints.items() if text in message]
    return f" (on the command line: {', '.join(found)})" if found else ""


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``sb3-psgail`` console script.

    Bad input (a :class:`~sb3_psgail.datatypes.errors.DataError`, ``ValueError``, missing file or unreachable Ray
    address) is reported as one line on stderr with exit code 2; SIGINT (Ctrl-C) as one line with exit code 130.
    ``--debug`` shows the traceback instead.
    """
    parser = build_parser()
    ns = parser.parse_args(argv)
    debug = bool(ns.debug)
    logging.basicConfig(level=logging.DEBUG if debug else logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    previous_format = warnings.formatwarning
    if not debug:
        warnings.formatwarning = _one_line_warnings  # type: ignore[assignment]
    try:
        return _run(ns, argv, debug)
    finally:
        warnings.formatwarning = previous_format  # main() may be called in-process (tests, notebooks)


def _run(ns: argparse.Namespace, argv: Sequence[str] | None, debug: bool) -> int:
    """Build the command's arguments and run it, turning bad input into one line on stderr and exit code 2."""
    given = sys.argv[1:] if argv is None else list(argv)
    if ns.command == "data" and "--path" in given:
        print("note: 'data --path' is deprecated; use --data (as every other command does)", file=sys.stderr)
    try:
        if ns.command == "train" and ns.resume:
            train_args, checkpoint = resume_args(ns)
            set_threads(train_args.threads)  # before any torch work
            run_train(train_args, checkpoint)
            return 0
        args: Any = build_args(COMMANDS[ns.command], ns)
        if ns.command == "train":
            check_recipe_data(args)
        if hasattr(args, "threads"):
            set_threads(args.threads)  # before any torch work
        RUNNERS[ns.command](args)  # type: ignore[operator]
    except MissingExtraError as err:
        if debug:
            raise
        # one line naming the extra, not a traceback: the user's install, not the code, is what needs changing
        raise SystemExit(f"sb3-psgail {ns.command}: {err}") from err
    except (ConfigError, DataError, ValueError, FileNotFoundError, ConnectionError) as exc:
        if debug:
            raise
        message = str(exc)
        print(f"sb3-psgail {ns.command}: error: {message}{_hint(message)}", file=sys.stderr)
        return 2
    except TrainingInterrupted as exc:
        print(f"sb3-psgail train: {exc}", file=sys.stderr)
        return 128 + exc.signum
    except KeyboardInterrupt:
        if debug:
            raise
        # Ctrl-C outside train's own handling: the commands write their outputs only once complete
        print(f"sb3-psgail {ns.command}: interrupted (SIGINT) before its output was written", file=sys.stderr)
        return 128 + signal.SIGINT
    except SystemExit as exc:  # the CLI's own checks (model path) exit with their message
        if debug or not isinstance(exc.code, str):
            raise
        print(f"sb3-psgail {ns.command}: error: {exc.code}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
