"""How every subcommand's ``--help`` reads: each option's default shown, descriptions without
reST markup. Pure: argparse only, so any command (deploy too) can use it without importing more.
"""

from __future__ import annotations

import argparse


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Every subcommand's --help: each option's help text ends with its default (none for a
    required option, a flag, or an option whose default is None: its help says what)."""

    def _get_help_string(self, action) -> str:
        default = action.default
        if action.required or default is None or default is False or default == "" \
                or default == argparse.SUPPRESS:
            return action.help or ""
        if isinstance(default, tuple | list):  # a chosen subset: name its members plainly
            return f"{action.help or ''} (default: {','.join(map(str, default))})"
        return super()._get_help_string(action)


def description(doc: str | None) -> str:
    """A module docstring's first line as a --help description (reST backticks removed)."""
    return (doc or "").strip().split("\n")[0].replace("``", "")
