"""Exceptions that the CLI turns into one-line messages.

Both subclass ``ValueError`` so library callers can catch either the
specific class or the builtin one.
"""

__all__ = ["AobenchError", "ConfigError", "UnknownNameError"]


class AobenchError(ValueError):
    """Base class for every error the suite reports to a user."""


class ConfigError(AobenchError):
    """A scenario, profile or override has a bad key, type or value."""


class UnknownNameError(AobenchError):
    """A scenario, profile or controller name is not registered."""

    def __init__(self, kind: str, name: str, choices):
        choices = sorted(choices)
        super().__init__(f"unknown {kind} {name!r}; valid choices: {', '.join(choices)}")
        self.name = name
        self.choices = choices
