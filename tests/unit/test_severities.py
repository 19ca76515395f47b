"""A STATUSTEXT's severity is named, never a bare number (MAVLink's MAV_SEVERITY, as PX4's
mavlink_log_* calls name it): a reader of ``say(4, …)`` must know that 4 is WARNING."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("flightstack", "groundstation", "training", "deploy", "benchmarks")
SENDERS = {"say", "_say", "send_text", "statustext_send"}
"""The calls whose first argument is a MAV_SEVERITY."""


def bare_severities(source: str) -> list[int]:
    """Line numbers of sender calls whose severity (first argument, or either branch of a
    conditional there) is a number literal."""
    lines = []
    for node in ast.walk(ast.parse(source)):
        if not (isinstance(node, ast.Call) and node.args):
            continue
        name = getattr(node.func, "attr", getattr(node.func, "id", None))
        first = node.args[0]
        options = [first.body, first.orelse] if isinstance(first, ast.IfExp) else [first]
        if name in SENDERS and any(isinstance(o, ast.Constant) and type(o.value) is int
                                   for o in options):
            lines.append(node.lineno)
    return lines


def test_the_rule_finds_a_bare_severity_and_passes_a_named_one():
    assert bare_severities("events.say(4, 'x')\nlink.send_text(0 if a else 6, 'y')") == [1, 2]
    assert bare_severities("events.say(mavlink.MAV_SEVERITY_WARNING, 'x')") == []


def test_no_statustext_severity_is_a_bare_number():
    found = [f"{path.relative_to(ROOT)}:{n}" for package in PACKAGES
             for path in sorted((ROOT / package).rglob("*.py"))
             for n in bare_severities(path.read_text())]
    assert not found, found
