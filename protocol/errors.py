"""Exception trees: the protocol's (what we were asked to do wrong apart from what the peer sent) and
the configuration's.

Every layer has one root of its own: :class:`ProtocolError` here, ``companion.errors.CompanionError``,
``plantsim.errors.PlantError`` and ``tools.errors.ToolError``; each class also subclasses the builtin
it is a case of. :class:`ConfigError` is apart from all of them: bad local input (an option, a
parameter, a key, a value in a file) is not a failure of any layer, every layer raises it at its
edge, and every command says it and exits 2.
"""

__all__ = ["ProtocolError", "LocalProtocolError", "RemoteProtocolError", "ConfigError"]


class ProtocolError(Exception):
    """Base of every error raised by this project's protocol code."""


class LocalProtocolError(ProtocolError, ValueError):
    """We were asked to do something invalid (bad argument, bad state)."""


class RemoteProtocolError(ProtocolError):
    """The peer sent something we cannot use (malformed frame, bad value)."""


class ConfigError(ValueError):
    """A configuration value (option, parameter, key) is invalid; the message names the option."""

    def __init__(self, option: str, message: str) -> None:
        super().__init__(f"{option}: {message}")
        self.option = option
        self.message = message
