"""The project's exception hierarchy.

Every user-facing failure is a :class:`GridmergeError`; the CLI turns one into a
single line on stderr and its ``exit_code``. Layers above ``mapping`` subclass
these rather than inventing their own roots, so the CLI needs to know only one.
"""

from __future__ import annotations

from pathlib import Path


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
