"""The docs cannot drift from the command line.

Every ``flatlands <subcommand> ...`` invocation in the README and ``docs/`` (fenced code
blocks and inline code) is checked against the argparse parsers: the subcommand exists,
every option it names is one of that subcommand's options, every ``evaluate`` / ``predict``
example writes somewhere (``--out``), and a default stated as "`--option ...` (default V)"
is the parser's default.
"""

from __future__ import annotations

import argparse
import re
from dataclasses import dataclass
from pathlib import Path

import pytest

from flatlands.cli import SUBCOMMANDS, build_parser

ROOT = Path(__file__).resolve().parents[1]
DOCUMENTS: tuple[Path, ...] = (ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")))

FENCE = re.compile(r"^```[^\n]*\n(.*?)^```", re.MULTILINE | re.DOTALL)
INLINE = re.compile(r"`([^`\n]+)`")
INVOCATION = re.compile(r"(?<![\w./-])flatlands\s+([a-z][a-z0-9_]*)((?:[^&;|`\n]|\|\|)*)")
OPTION = re.compile(r"(?<![\w-])(--[a-z][a-z0-9-]*|-[A-Za-z])(?![\w-])")
STATED_DEFAULT = re.compile(
    r"`(--[a-z][a-z0-9-]*)[^`]*`\s*\(default\b:?\s*`?([^`),;\s]+)`?[),;\s]")
PYTHON_WORDS = frozenset({"import"})
"""Words after "flatlands" that belong to Python (``from flatlands import ...``), not the CLI."""
OUTPUT_OPTIONAL = frozenset({"--compare"})
"""An evaluate example with one of these writes to stdout unless --out is given."""


@dataclass(frozen=True)
class Invocation:
    """One documented ``flatlands`` command: where it is and what it names."""

    document: str
    line: int
    subcommand: str
    text: str
    in_code_block: bool

    @property
    def options(self) -> list[str]:
        return OPTION.findall(self.text)

    def __str__(self) -> str:
        return f"{self.document}:{self.line}: flatlands {self.subcommand}{self.text}"


def _line_of(text: str, offset: int) -> int:
    return text.count("\n", 0, offset) + 1


def invocations(path: Path) -> list[Invocation]:
    """Every documented invocation in ``path``; a code block's ``\\`` continuations are
    joined so a command's options on its following lines count."""
    text = path.read_text()
    name = path.relative_to(ROOT).as_posix() if path.is_relative_to(ROOT) else path.name
    found: list[Invocation] = []
    blocks: list[tuple[int, int]] = []
    for block in FENCE.finditer(text):
        blocks.append(block.span())
        body = block.group(1)
        joined = re.sub(r"\\\n", " ", body)
        for match in INVOCATION.finditer(joined):
            line = _line_of(text, block.start(1) + body.find(match.group(0).split()[0]))
            found.append(Invocation(name, line, match.group(1), match.group(2), True))
    for span in INLINE.finditer(text):
        if any(start <= span.start() < end for start, end in blocks):
            continue
        for match in INVOCATION.finditer(span.group(1)):
            found.append(Invocation(name, _line_of(text, span.start()), match.group(1),
                                    match.group(2), False))
    return [found_ for found_ in found if found_.subcommand not in PYTHON_WORDS]


ALL_INVOCATIONS: list[Invocation] = [i for path in DOCUMENTS for i in invocations(path)]


def _subparsers() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


SUBPARSERS = _subparsers()


def test_the_docs_are_read() -> None:
    """The extraction finds what a reader sees (guards against a regex that finds nothing)."""
    readme = [i for i in ALL_INVOCATIONS if i.document == "README.md"]
    assert len(readme) >= 40
    assert {i.subcommand for i in readme} >= {"build", "pack", "train", "evaluate",
                                               "complete", "demo", "models", "fuse"}
    multiline = [i for i in readme if i.in_code_block and i.text.count("--") >= 5]
    assert multiline, "no continued code-block command was joined"


def test_extraction_on_a_hand_made_document(tmp_path: Path) -> None:
    """A hand-made document: a continued command, an inline one, Python and a pipe."""
    document = tmp_path / "probe.md"
    document.write_text(
        "Run `flatlands pack A B` then\n\n```bash\nflatlands evaluate --data D \\\n"
        "  --method M -K 4 --out O && flatlands report O --out R\n```\n\n"
        "`from flatlands import metrics` and `flatlands models | head`.\n")
    found = invocations(document)
    assert [(i.subcommand, i.line) for i in found] == [
        ("evaluate", 4), ("report", 4), ("pack", 1), ("models", 8)]
    assert found[0].options == ["--data", "--method", "-K", "--out"]
    assert found[1].options == ["--out"]


@pytest.mark.parametrize("invocation", ALL_INVOCATIONS, ids=str)
def test_documented_subcommand_and_options_exist(invocation: Invocation) -> None:
    assert invocation.subcommand in SUBCOMMANDS, f"{invocation}: no such subcommand"
    known = set(SUBPARSERS[invocation.subcommand]._option_string_actions)
    unknown = [option for option in invocation.options if option not in known]
    assert not unknown, f"{invocation}: unknown options {unknown}"


@pytest.mark.parametrize(
    "invocation",
    [i for i in ALL_INVOCATIONS if i.subcommand in ("evaluate", "predict") and i.in_code_block
     and i.options and not OUTPUT_OPTIONAL.intersection(i.options)], ids=str)
def test_evaluate_and_predict_examples_write_somewhere(invocation: Invocation) -> None:
    assert "--out" in invocation.options, f"{invocation}: no --out"


def _stated_defaults() -> list[tuple[str, int, str, str]]:
    stated = []
    for path in DOCUMENTS:
        text = path.read_text()
        for match in STATED_DEFAULT.finditer(text):
            stated.append((path.relative_to(ROOT).as_posix(), _line_of(text, match.start()),
                           match.group(1), match.group(2)))
    return stated


STATED = _stated_defaults()


def test_some_defaults_are_stated() -> None:
    assert len(STATED) >= 3


@pytest.mark.parametrize("document, line, option, value", STATED,
                         ids=[f"{d}:{n}:{o}" for d, n, o, _ in STATED])
def test_stated_default_is_the_parsers(document: str, line: int, option: str,
                                       value: str) -> None:
    owners = [parser for parser in SUBPARSERS.values()
              if option in parser._option_string_actions]
    assert owners, f"{document}:{line}: no subcommand has {option}"
    defaults = {str(parser._option_string_actions[option].default) for parser in owners}
    assert value in defaults, f"{document}:{line}: {option} default {value}, parser {defaults}"


SHIPPED_BENCHMARKS = [i for i in ALL_INVOCATIONS if i.subcommand == "benchmark"
                      and i.in_code_block and "--checkpoints" not in i.options
                      and "NAME" not in i.text]
"""Documented benchmark commands that rely on the shipped models alone."""


def test_a_shipped_benchmark_example_is_documented() -> None:
    assert SHIPPED_BENCHMARKS


@pytest.mark.parametrize("invocation", SHIPPED_BENCHMARKS, ids=str)
def test_a_shipped_benchmark_example_finds_a_model_for_every_method(
        invocation: Invocation) -> None:
    """What ``flatlands benchmark`` checks before it runs: every listed method has a model
    for the command's conditioning (the README's example once named models that ship only
    for the open conditioning, under the paper conditioning's default)."""
    from flatlands.workflows.benchmark import BenchmarkConfig, plan_methods

    args = build_parser().parse_args(["benchmark", *invocation.text.split()])
    planned = plan_methods(BenchmarkConfig(data=args.data, methods=tuple(args.methods),
                                           conditioning=args.conditioning))
    assert len(planned) == len(args.methods)
