"""Exception tree: what we were asked to do wrong (local) apart from what the peer sent (remote)."""

__all__ = ["ProtocolError", "LocalProtocolError", "RemoteProtocolError", "ConfigError"]


class ProtocolError(Exception):
    """Base of every error raised by this project's protocol code."""


class LocalProtocolError(ProtocolError, ValueError):
    """We were asked to do something invalid (bad argument, bad state)."""


class RemoteProtocolError(ProtocolError):
    """The peer sent something we cannot use (malformed frame, bad value)."""


class ConfigError(LocalProtocolError):
    """A configuration value (option, parameter, key) is invalid; the message names the option."""

    def __init__(self, option: str, message: str) -> None:
        super().__init__(f"{option}: {message}")
        self.option = option
        self.message = message
