"""Every subcommand's --help as a user reads it: each option explained, its default shown, the
description plain text (flightstack/core/help.py), and ``mpcgps --version``."""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys

import pytest

from benchmarks.options import PARTS
from flightstack import cli
from flightstack.core.help import HelpFormatter
from flightstack.core.registry import WORLDS


def parser_of(name: str, monkeypatch) -> argparse.ArgumentParser:
    """The parser whose help ``mpcgps NAME --help`` prints, caught as it formats it."""
    seen: list[argparse.ArgumentParser] = []
    real = argparse.ArgumentParser.format_help

    def catch(self):
        seen.append(self)
        return real(self)

    monkeypatch.setattr(argparse.ArgumentParser, "format_help", catch)
    try:
        code = cli.main([name, "--help"])
    except SystemExit as done:
        code = done.code
    assert code == 0 and seen, name
    return seen[-1]


@pytest.mark.parametrize("name", sorted(cli.SUBCOMMANDS))
def test_every_option_has_help_and_its_default_shows(name, monkeypatch, capsys):
    p = parser_of(name, monkeypatch)
    out = capsys.readouterr().out
    assert p.formatter_class is HelpFormatter, name
    assert "``" not in out and ":func:" not in out, out
    for action in p._actions:
        if isinstance(action, argparse._HelpAction):
            continue
        what = "/".join(action.option_strings) or action.dest
        assert action.help, f"mpcgps {name} {what}: no help text"
        shown = HelpFormatter(name)._get_help_string(action)
        if not (action.required or action.default in (None, False, "", argparse.SUPPRESS)):
            assert "default" in shown, f"mpcgps {name} {what}: default not shown"


def test_version(capsys):
    assert cli.main(["--version"]) == 0
    assert capsys.readouterr().out.startswith("mpcgps ")


HEAVY = ("numba", "pymavlink", "torch", "onnx", "onnxruntime", "matplotlib", "scipy", "ray")
"""Libraries a command loads to run, which its --help must not wait for."""


@pytest.mark.parametrize("name", sorted(cli.SUBCOMMANDS))
def test_help_answers_without_loading_the_libraries_the_command_runs_on(name):
    code = (f"import contextlib, io, json, sys\nfrom flightstack import cli\n"
            f"with contextlib.redirect_stdout(io.StringIO()):\n"
            f"    try:\n        cli.main([{name!r}, '--help'])\n"
            f"    except SystemExit:\n        pass\n"
            f"print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in {HEAVY!r})))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60, check=True)
    assert json.loads(out.stdout.strip().splitlines()[-1]) == [], name


@pytest.mark.parametrize("name", ["fly", "sitl"])
def test_world_help_names_every_built_in_world(name, monkeypatch, capsys):
    (world,) = [a for a in parser_of(name, monkeypatch)._actions if "--world" in a.option_strings]
    assert set(WORLDS.names()) <= set(re.findall(r"[\w-]+", world.help)), world.help


def test_bench_help_is_one_usage_block_naming_the_parts(capsys):
    assert cli.main(["bench", "--help"]) == 0
    out = capsys.readouterr().out
    assert out.count("usage:") == 1 and out.startswith("usage: mpcgps bench [PART ...]"), out
    assert all(part in out for part in PARTS) and "--quick" in out
