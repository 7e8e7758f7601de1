"""Argument types and checks shared by the sub-commands: refuse bad input before anything runs.

Exit codes of every sub-command: 0 success, 1 the experiment ran and failed (``coreach run``,
``coreach learn`` when no certificate was found), 2 a bad argument or input file. A refused input
is reported as ONE line on stderr, ``coreach <command>: error: <what>``, where ``<what>`` names
the option or file (and the line, column, table and key when they apply), the value and what was
expected; there is no traceback.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any, Protocol

from coreach.exceptions import ConfigurationError

__all__ = [
    "SubParsers",
    "EXIT_OK",
    "EXIT_FAILED",
    "EXIT_USAGE",
    "MAX_SEED",
    "seed",
    "cpu_set",
    "fifo_priority",
    "check_input_file",
    "check_output_dir",
    "check_output_file",
    "read_cell_and_config",
    "report",
]



class SubParsers(Protocol):
    """What a sub-command's ``register`` needs of ``ArgumentParser.add_subparsers()``'s result.

    argparse names that object's class only privately; this protocol is its public face.
    """

    def add_parser(self, name: str, **kwargs: Any) -> argparse.ArgumentParser:
        """Add the sub-command ``name``: ``help`` for the parent's list, the rest as
        :class:`argparse.ArgumentParser` takes them."""
        ...


EXIT_OK = 0
EXIT_FAILED = 1
EXIT_USAGE = 2

MAX_SEED = 2**32 - 1
"""Largest seed: every random generator the commands seed (numpy, scikit-learn) takes it."""


def seed(text: str) -> int:
    """argparse type of ``--seed``: an integer in [0, MAX_SEED] (``-1``, ``1.5``, ``abc`` refused)."""
    try:
        value = int(text.strip(), 10)
    except ValueError:
        value = -1
    if value < 0 or value > MAX_SEED:
        raise argparse.ArgumentTypeError(f"got {text!r}, expected an integer in [0, {MAX_SEED}]")
    return value


def cpu_set(text: str) -> frozenset[int]:
    """An argparse type: CPU numbers separated by commas (``1``, ``0,1``) for an affinity."""
    try:
        cpus = frozenset(int(c) for c in text.split(","))
    except ValueError:
        cpus = frozenset({-1})
    if not cpus or min(cpus) < 0:
        raise argparse.ArgumentTypeError(f"got {text!r}, expected CPU numbers like 1 or 0,1")
    return cpus


def fifo_priority(text: str) -> int:
    """An argparse type: a SCHED_FIFO priority, an integer in [1, 99]."""
    value = int(text) if text.strip().isdigit() else -1
    if not 1 <= value <= 99:
        raise argparse.ArgumentTypeError(f"got {text!r}, expected a SCHED_FIFO priority in [1, 99]")
    return value


def check_input_file(option: str, path: Path) -> None:
    """Refuse an input file that does not exist or is a directory (before it is read).

    Raises:
        ConfigurationError: The field is ``option``.
    """
    if path.is_dir():
        raise ConfigurationError(option, str(path), "a file, not a directory")
    if not path.is_file():
        raise ConfigurationError(option, str(path), "an existing file (there is none)")


def read_cell_and_config(cell: Path, config: Path | None) -> tuple[Any, Any]:
    """The ``CELL.toml`` and the optional ``--config`` scenario TOML, checked and read.

    Returns:
        ``(CellConfig, ScenarioConfig)``; the default ``ScenarioConfig()`` without ``config``.

    Raises:
        ConfigurationError: A missing file, or an invalid one (the message names file and key).
    """
    from coreach.robots.cell_config import CellConfig
    from coreach.sim.config import ScenarioConfig, load_scenario_config

    check_input_file("CELL.toml", cell)
    cell_config = CellConfig.from_toml(cell)
    if config is None:
        return cell_config, ScenarioConfig()
    check_input_file("--config", config)
    return cell_config, load_scenario_config(config)


def _nearest_existing(path: Path) -> Path:
    current = path.absolute()
    while not current.exists() and current != current.parent:
        current = current.parent
    return current


def _check_creatable(option: str, path: Path) -> None:
    """``path`` does not exist; refuse it unless it can be made (its nearest ancestor is a writable directory)."""
    ancestor = _nearest_existing(path.parent)
    if not ancestor.is_dir():
        raise ConfigurationError(option, str(path), f"a path under a directory ({ancestor} is a file)")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise ConfigurationError(option, str(path), f"a path under a writable directory ({ancestor} is not)")


def check_output_dir(option: str, path: Path, overwrite: bool) -> None:
    """Refuse an output directory that is a file, or holds a previous run unless ``overwrite``.

    A previous run is a directory holding ``summary.json``; its files are replaced with
    ``overwrite``. A missing directory is accepted if it can be created.

    Raises:
        ConfigurationError: The field is ``option``.
    """
    if not path.exists():
        _check_creatable(option, path)
        return
    if not path.is_dir():
        raise ConfigurationError(option, str(path), "a directory for the outputs, not an existing file")
    if (path / "summary.json").exists() and not overwrite:
        raise ConfigurationError(
            option, str(path), "a new directory: it holds a previous run (summary.json); "
            "give --overwrite to replace its files",
        )
    if not os.access(path, os.W_OK | os.X_OK):
        raise ConfigurationError(option, str(path), "a writable directory")


def check_output_file(option: str, path: Path, overwrite: bool, *, parent_must_exist: bool = True) -> None:
    """Refuse an output file that is a directory, exists (unless ``overwrite``), or cannot be written.

    Args:
        option: The option's name, for the message.
        path: The file to be written.
        overwrite: Replace an existing file.
        parent_must_exist: Refuse a file whose directory does not exist; otherwise the writer
            creates it, and the nearest existing ancestor must be a writable directory.

    Raises:
        ConfigurationError: The field is ``option``.
    """
    if path.is_dir():
        raise ConfigurationError(option, str(path), "a file name, not a directory")
    if path.exists():
        if not overwrite:
            raise ConfigurationError(option, str(path), "a new file: it exists; give --overwrite to replace it")
        if not os.access(path, os.W_OK):
            raise ConfigurationError(option, str(path), "a writable file")
        return
    parent = path.absolute().parent
    if parent_must_exist:
        if not parent.is_dir():
            raise ConfigurationError(option, str(path), f"a file in an existing directory ({parent} is not one)")
        if not os.access(parent, os.W_OK | os.X_OK):
            raise ConfigurationError(option, str(path), f"a file in a writable directory ({parent} is not)")
        return
    _check_creatable(option, path)


def report(command: str, error: Exception | str) -> int:
    """Write ``coreach <command>: error: <error>`` as one line on stderr; returns EXIT_USAGE."""
    text = " ".join(str(error).split("\n")).strip()
    print(f"coreach {command}: error: {text}", file=sys.stderr)
    return EXIT_USAGE
