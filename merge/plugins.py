"""Bring your own method: estimators and merge rules from entry points or ``module:attribute``.

A benchmark is for comparing methods, the user's own included. Where a
built-in id is expected (``--estimator``, ``--method``), a plug-in can be
named instead:

* ``package.module:attribute`` or ``path/to/file.py:attribute``: imported on demand;
* a name registered by an installed package under the entry-point group
  :data:`ESTIMATOR_GROUP` (``gridmerge.estimators``) or :data:`RULE_GROUP`
  (``gridmerge.rules``).

The contracts (``docs/merge.md`` has an example, ``docs/examples/plugin.py``):
an estimator is a callable ``(a, b) -> merge.Alignment`` (the pose of map b's
frame in map a's frame, a confidence in [0, 1]); a rule is a
:class:`merge.rules.MergeRule`. What cannot be loaded, or is not what the
contract says, is a :class:`mapping.ConfigError` naming it (exit code 2).
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
from pathlib import Path

from mapping import ConfigError, unknown_name

ESTIMATOR_GROUP = "gridmerge.estimators"
RULE_GROUP = "gridmerge.rules"


def _entry_points(group: str) -> dict:
    """The entry points of ``group`` by name (importlib.metadata is imported only when asked)."""
    import importlib.metadata

    return {ep.name: ep for ep in importlib.metadata.entry_points(group=group)}


def is_plugin_spec(name: str) -> bool:
    """Whether ``name`` names an attribute of a module or file (``module:attribute``)."""
    return ":" in name


def load_plugin(name: str, group: str, kind: str, builtins: list[str]):
    """What ``name`` names: ``module:attribute``, ``file.py:attribute``, or an entry point of ``group``."""
    if not is_plugin_spec(name):
        found = _entry_points(group)
        if name not in found:
            also = f"; or a plug-in: module:attribute, file.py:attribute, or an entry point of {group}"
            raise ConfigError(unknown_name(kind, name, [*builtins, *sorted(found)], also=also))
        try:
            return found[name].load()
        except Exception as exc:  # a broken third-party package: say which, not how it fell over
            raise ConfigError(
                f"{kind} plug-in {name!r} ({group}) could not be loaded: {_first_line(exc)}"
            ) from None
    module_name, _, attribute = name.rpartition(":")
    try:
        if module_name.endswith(".py"):
            path = Path(module_name)
            if not path.is_file():
                raise ConfigError(f"{kind} plug-in {name!r}: no file {path}")
            spec = importlib.util.spec_from_file_location(f"gridmerge_plugin_{path.stem}", path)
            module = importlib.util.module_from_spec(spec)
            sys.modules[spec.name] = module
            spec.loader.exec_module(module)
        else:
            module = importlib.import_module(module_name)
    except ConfigError:
        raise
    except Exception as exc:
        raise ConfigError(f"{kind} plug-in {name!r} could not be imported: {_first_line(exc)}") from None
    if not attribute or not hasattr(module, attribute):
        raise ConfigError(f"{kind} plug-in {name!r}: {module_name} has no attribute {attribute!r}")
    return getattr(module, attribute)


def _first_line(exc: Exception) -> str:
    """An exception as one line (a plug-in's SyntaxError can span several), with its type."""
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0] if text else ''}"
