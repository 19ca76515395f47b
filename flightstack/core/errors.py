"""Errors raised for bad configuration or input, each naming the file and the field at fault."""

import difflib
from collections.abc import Iterable


class ConfigError(ValueError):
    """A configuration file or value is malformed; the message names the file and field."""


class Unsupported(ValueError):
    """A request the vehicle does not implement (a command answered MAV_RESULT_UNSUPPORTED,
    as PX4 answers what it cannot do); the message says what is."""


class WorldError(ConfigError):
    """A world file or generator request is malformed or infeasible; names the field."""


def unknown_key(source: str, key: str, known: Iterable[str], table: str = "") -> ConfigError:
    """The error for an unknown key: the file, the key, its table and the nearest known key
    when one is close (difflib), since most unknown keys are typos."""
    near = difflib.get_close_matches(key, list(known), n=1)
    return ConfigError(f"{source}: unknown key '{key}'" + (f" in [{table}]" if table else "")
                       + (f"; did you mean '{near[0]}'?" if near else ""))
