"""Argument types and path checks shared by the sub-commands (coreach.commands.arguments)."""

from __future__ import annotations

import argparse

import pytest
from hypothesis import given
from hypothesis import strategies as st

from coreach.commands.arguments import (
    cpu_set,
    fifo_priority,
    MAX_SEED,
    check_input_file,
    check_output_dir,
    check_output_file,
    report,
    seed,
)
from coreach.exceptions import ConfigurationError


@given(st.integers(0, MAX_SEED))
def test_every_seed_in_range_is_read_back(value):
    assert seed(str(value)) == value


@given(st.one_of(st.integers(max_value=-1), st.integers(min_value=MAX_SEED + 1)))
def test_seeds_out_of_range_are_refused(value):
    with pytest.raises(argparse.ArgumentTypeError, match=r"expected an integer in \[0, "):
        seed(str(value))


@pytest.mark.parametrize("text", ["1.5", "abc", "", "1e3", "0x10", "nan"])
def test_non_integer_seeds_are_refused(text):
    with pytest.raises(argparse.ArgumentTypeError, match=repr(text)):
        seed(text)


def test_output_directory_rules(tmp_path):
    check_output_dir("--out", tmp_path / "new" / "deeper", overwrite=False)  # created later
    check_output_dir("--out", tmp_path, overwrite=False)  # exists, no previous run
    (tmp_path / "summary.json").write_text("{}")
    with pytest.raises(ConfigurationError, match="--overwrite") as info:
        check_output_dir("--out", tmp_path, overwrite=False)
    assert info.value.field == "--out"
    check_output_dir("--out", tmp_path, overwrite=True)
    (tmp_path / "file").write_text("")
    with pytest.raises(ConfigurationError, match="not an existing file"):
        check_output_dir("--out", tmp_path / "file", overwrite=True)
    with pytest.raises(ConfigurationError, match="is a file"):
        check_output_dir("--out", tmp_path / "file" / "sub", overwrite=True)


def test_output_file_rules(tmp_path):
    check_output_file("--x", tmp_path / "a.csv", overwrite=False)
    with pytest.raises(ConfigurationError, match="existing directory"):
        check_output_file("--x", tmp_path / "no" / "a.csv", overwrite=False)
    check_output_file("--x", tmp_path / "no" / "a.csv", overwrite=False, parent_must_exist=False)
    (tmp_path / "a.csv").write_text("")
    with pytest.raises(ConfigurationError, match="--overwrite"):
        check_output_file("--x", tmp_path / "a.csv", overwrite=False)
    check_output_file("--x", tmp_path / "a.csv", overwrite=True)
    with pytest.raises(ConfigurationError, match="not a directory"):
        check_output_file("--x", tmp_path, overwrite=True)


def test_input_file_rules(tmp_path):
    with pytest.raises(ConfigurationError, match="there is none") as info:
        check_input_file("--config", tmp_path / "none.toml")
    assert info.value.field == "--config"
    with pytest.raises(ConfigurationError, match="not a directory"):
        check_input_file("--config", tmp_path)
    (tmp_path / "a.toml").write_text("")
    check_input_file("--config", tmp_path / "a.toml")


def test_report_writes_one_line_and_returns_2(capsys):
    assert report("run", ConfigurationError("f.toml:3: a.b", "x\ny", "a number")) == 2
    err = capsys.readouterr().err
    assert err.startswith("coreach run: error: f.toml:3: a.b: got ") and err.count("\n") == 1


@pytest.mark.parametrize("text, cpus", [("1", {1}), ("0,1", {0, 1}), (" 0 , 1 ", {0, 1})])
def test_cpu_set_reads_a_comma_separated_list(text: str, cpus: set[int]) -> None:
    assert cpu_set(text) == frozenset(cpus)


@pytest.mark.parametrize("text", ["", "a", "-1", "0,,1", "1.5"])
def test_cpu_set_refuses_what_is_not_a_cpu_list(text: str) -> None:
    with pytest.raises(argparse.ArgumentTypeError, match="CPU numbers"):
        cpu_set(text)


@pytest.mark.parametrize("text, expected", [("1", 1), ("20", 20), ("99", 99)])
def test_fifo_priority_takes_1_to_99(text: str, expected: int) -> None:
    assert fifo_priority(text) == expected


@pytest.mark.parametrize("text", ["0", "100", "-5", "x", "1.5", ""])
def test_fifo_priority_refuses_values_outside_1_to_99(text: str) -> None:
    with pytest.raises(argparse.ArgumentTypeError, match=r"\[1, 99\]"):
        fifo_priority(text)


class _OnlyAddParser:
    """A SubParsers with nothing but ``add_parser``: what ``register`` may rely on."""

    def __init__(self) -> None:
        self.parsers: dict[str, argparse.ArgumentParser] = {}

    def add_parser(self, name: str, **kwargs) -> argparse.ArgumentParser:
        kwargs.pop("help", None)  # a sub-command's one-liner in the parent's list
        self.parsers[name] = argparse.ArgumentParser(prog=name, **kwargs)
        return self.parsers[name]


@pytest.mark.parametrize(
    "module", ["demo", "run", "learn", "live", "virtual_cell", "workspace", "study"]
)
def test_every_command_registers_through_the_public_subparsers_protocol(module):
    import importlib

    mod = importlib.import_module(f"coreach.commands.{module}")
    sub = _OnlyAddParser()
    mod.register(sub)
    assert len(sub.parsers) == 1
    (parser,) = sub.parsers.values()
    assert parser.format_usage()  # a usable parser, built with add_parser alone
