"""The project's exception hierarchy.

Every user-facing failure is a :class:`GridmergeError`; the CLI turns one into a
single line on stderr and its ``exit_code``. Layers above ``mapping`` subclass
these rather than inventing their own roots, so the CLI needs to know only one.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable
from pathlib import Path


def unknown_name(kind: str, name: object, valid: Iterable[str], *, also: str = "") -> str:
    """The message for a name that no registry or schema holds: the nearest valid one, then them all.

    Every registry (worlds, scenarios, presets, rules, estimators, executors,
    controllers) and every YAML schema says it the same way. ``also`` names
    what else is accepted besides the names.

    >>> unknown_name("world", "ofice-v0", ["office-v0", "cave-v0"])
    "unknown world 'ofice-v0'; did you mean 'office-v0'? valid: office-v0, cave-v0"
    """
    valid = [str(v) for v in valid]
    near = difflib.get_close_matches(str(name), valid, n=1)
    hint = f"; did you mean {near[0]!r}? " if near else "; "
    return f"unknown {kind} {name!r}{hint}valid: {', '.join(valid)}{also}"


class GridmergeError(Exception):
    """A user-facing failure: bad input, bad config, an unwritable output.

    Parameters
    ----------
    message
        What is wrong, quoting the offending value.
    path
        The file the problem is about, if any; it is prefixed to the message.
    """

    exit_code = 2

    def __init__(self, message: str, *, path: str | Path | None = None) -> None:
        self.path = None if path is None else Path(path)
        self.message = message
        super().__init__(f"{self.path}: {message}" if self.path is not None else message)


class MapFormatError(GridmergeError):
    """A map file (image or YAML) that cannot be parsed or is inconsistent."""


class MapValueError(GridmergeError):
    """A map or argument whose values are invalid (NaN cells, bad resolution, too large)."""


class GridMismatchError(GridmergeError):
    """Grids that must share a geometry (shape, resolution, origin) do not."""


class ConfigError(GridmergeError):
    """A config file or option that is unknown, misspelt or out of range."""


class OutputError(GridmergeError):
    """An output path that cannot be written."""
