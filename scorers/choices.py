"""Named choices given on the command line (a strategy, a mode), parsed with one error."""

from __future__ import annotations

from enum import Enum

from scorers.errors import ConfigError


class Choice(str, Enum):
    """A str enum whose ``parse`` names the choices it knows when given another."""

    @classmethod
    def parse(cls, name: str | Choice) -> Choice:
        """The member called ``name``; ConfigError "unknown <kind> 'x' (known: ...)"."""
        try:
            return cls(name)
        except ValueError:
            known = ", ".join(member.value for member in cls)
            raise ConfigError(f"unknown {cls.__name__.lower()} '{name}' (known: {known})") from None
