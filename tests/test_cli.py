"""Tests for the ``flatlands`` console command and its ``methods`` subcommand."""

import argparse

import pytest

from flatlands import cli
from flatlands.commands import methods as methods_command

NAIVE_NAMES = ["all_obstacle", "all_floor", "nn_propagation", "uniform_random"]


def _method_lines(output):
    return [line for line in output.splitlines() if line.strip()]


def test_methods_command_lists_naive_methods(capsys):
    parser = argparse.ArgumentParser(prog="flatlands")
    methods_command.register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["methods"])
    assert args.func(args) == 0
    lines = _method_lines(capsys.readouterr().out)
    assert [line.split()[0] for line in lines][:4] == NAIVE_NAMES
    kinds = {line.split()[0]: line.split()[1] for line in lines}
    assert kinds["uniform_random"] == "stochastic"
    assert kinds["nn_propagation"] == "deterministic"


def test_main_methods_prints_naive_names(capsys):
    assert cli.main(["methods"]) == 0
    names = [line.split()[0] for line in _method_lines(capsys.readouterr().out)]
    for name in NAIVE_NAMES:
        assert name in names


def test_main_help_lists_subcommands(capsys):
    with pytest.raises(SystemExit) as info:
        cli.main(["--help"])
    assert info.value.code == 0
    output = capsys.readouterr().out
    for name in cli.SUBCOMMANDS:
        assert name in output


def test_main_without_command_is_a_usage_error():
    with pytest.raises(SystemExit) as info:
        cli.main([])
    assert info.value.code == 2


@pytest.mark.parametrize("name", cli.SUBCOMMANDS)
def test_every_subcommand_has_help(name, capsys):
    with pytest.raises(SystemExit) as info:
        cli.main([name, "--help"])
    assert info.value.code == 0
    assert f"usage: flatlands {name}" in capsys.readouterr().out


def test_an_unknown_option_gets_the_subcommands_usage(capsys):
    with pytest.raises(SystemExit) as info:
        cli.main(["evaluate", "--data", "d", "--method", "all_floor", "--out", "o", "--bogus"])
    err = capsys.readouterr().err
    assert info.value.code == 2 and err.startswith("usage: flatlands evaluate ")
    assert err.rstrip().endswith("flatlands evaluate: error: unrecognized arguments: --bogus")
