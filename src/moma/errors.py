"""Errors moma raises on bad input. The CLI prints them as one readable line."""


class MomaError(Exception):
    """Base class: something the user can fix (a file, a flag, a field)."""


class DataError(MomaError, ValueError):
    """Demonstration data that fails validation: names the file, the trajectory and the field."""


class ConfigError(MomaError, ValueError):
    """A configuration value or flag that cannot be used."""
