"""Errors raised for bad configuration or input, each naming the file and the field at fault."""


class ConfigError(ValueError):
    """A configuration file or value is malformed; the message names the file and field."""


class WorldError(ConfigError):
    """A world file or generator request is malformed or infeasible; names the field."""
