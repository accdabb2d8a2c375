"""``--config companion.toml``: every command-line option as a TOML key; the command line wins.

A key is the option's long name without the leading dashes (``connect``, ``baud``,
``engage-channel``; underscores are accepted for dashes). Values are TOML values of the option's
kind: strings, numbers, ``true`` for a flag (``false`` leaves it off), and a list for a repeatable
option (``param = ["kp=0.2", "L=50"]``). An unknown key, a value of the wrong kind, or a nested table
is an error naming the key and the file. The file is turned into command-line words placed *before*
the real ones, so the parser checks both the same way and a later (command-line) value replaces the
file's; a repeatable option's values from both are kept, file first. Keys are never secrets: the
signing key stays in its own file (``signing-key-file``) or the environment.
"""

from __future__ import annotations

import argparse
import difflib
import sys
from collections.abc import Sequence
from typing import Any

from protocol.errors import ConfigError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = ["config_argv", "option_keys", "split_config", "example_config"]

_OPTION = "--config"
_NOT_IN_FILE = {"help", "config"}


def option_keys(parser: argparse.ArgumentParser) -> dict[str, argparse.Action]:
    """Key -> argparse action for every long option of ``parser`` that a file may set."""
    out: dict[str, argparse.Action] = {}
    for a in parser._actions:  # argparse has no public accessor for its actions
        longs = [s for s in a.option_strings if s.startswith("--")]
        if not longs:
            continue
        key = longs[0][2:]
        if key in _NOT_IN_FILE:
            continue
        out[key] = a
    return out


def _words(key: str, value: Any, action: argparse.Action, where: str) -> list[str]:
    flag = next(s for s in action.option_strings if s.startswith("--"))
    if isinstance(action, (argparse._StoreTrueAction, argparse._StoreFalseAction)):
        if not isinstance(value, bool):
            raise ConfigError(_OPTION, f"{where}: key {key!r} is a flag: write true or false, got {value!r}")
        return [flag] if value else []
    if isinstance(value, dict):
        raise ConfigError(_OPTION, f"{where}: key {key!r}: tables are not options (write {key} = VALUE)")
    if isinstance(action, argparse._AppendAction):
        items = value if isinstance(value, list) else [value]
        out: list[str] = []
        for v in items:
            out += _words(key, v, argparse._StoreAction(action.option_strings, action.dest), where)
        return out
    if isinstance(value, (list, bool)):
        raise ConfigError(_OPTION, f"{where}: key {key!r} takes one value, got {value!r}")
    if isinstance(value, float) and value == int(value) and action.type is int:
        value = int(value)
    return [flag, str(value)]


def config_argv(path: str, parser: argparse.ArgumentParser) -> list[str]:
    """The command-line words equivalent to the TOML file at ``path`` for ``parser``.

    Raises
    ------
    ConfigError
        Naming ``--config``: the file cannot be read or is not TOML, an unknown key (with the
        closest known one), a value of the wrong kind.
    """
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except OSError as exc:
        raise ConfigError(_OPTION, f"cannot read {path!r}: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(_OPTION, f"{path}: not valid TOML: {exc}") from None
    keys = option_keys(parser)
    argv: list[str] = []
    for raw_key, value in data.items():
        key = raw_key.replace("_", "-")
        if key not in keys:
            close = difflib.get_close_matches(key, list(keys), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ConfigError(_OPTION, f"{path}: unknown key {raw_key!r}{hint}")
        argv += _words(key, value, keys[key], path)
    return argv


def split_config(argv: Sequence[str]) -> tuple[str | None, list[str]]:
    """(``--config`` path or None, the other words) of ``argv``; ``--config=PATH`` is accepted too."""
    rest: list[str] = []
    path = None
    args = list(argv)
    i = 0
    while i < len(args):
        w = args[i]
        if w == "--":
            rest += args[i:]
            break
        if w == "--config":
            if i + 1 >= len(args):
                raise ConfigError(_OPTION, "needs a file path")
            path = args[i + 1]
            i += 2
            continue
        if w.startswith("--config="):
            path = w.split("=", 1)[1]
            i += 1
            continue
        rest.append(w)
        i += 1
    return path, rest


def example_config(parser: argparse.ArgumentParser) -> str:
    """A commented TOML file listing every key with its default (``companion --print-config``)."""
    lines = ["# companion configuration: every key is a command-line option without '--'; the command line wins."]
    for key, a in option_keys(parser).items():
        if a.dest in ("print_config",):
            continue
        lines.append("")
        if a.help:
            help_text = a.help.replace("%(default)s", str(a.default))
            for chunk in _wrap(help_text, 96):
                lines.append(f"# {chunk}")
        if isinstance(a, (argparse._StoreTrueAction,)):
            lines.append(f"# {key} = false")
        elif isinstance(a, argparse._AppendAction):
            lines.append(f"# {key} = []")
        elif a.default is None:
            lines.append(f"# ({key}: not set by default)")
        elif isinstance(a.default, str):
            lines.append(f'# {key} = "{a.default}"')
        else:
            lines.append(f"# {key} = {a.default}")
    return "\n".join(lines) + "\n"


def _wrap(text: str, width: int) -> list[str]:
    import textwrap

    return textwrap.wrap(" ".join(text.split()), width)
