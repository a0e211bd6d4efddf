"""The benchmark's result table: resumable, atomically written, in a canonical order.

``trials.csv`` holds one row per trial and merge rule. The file is rewritten
atomically after every finished trial, so a kill at any moment leaves either
the table before that trial or the table after it: never a torn row, never a
duplicate. On resume, trials whose rows are present are skipped; the final
table is sorted by trial index and rule, so it does not depend on which
worker finished first. ``bench.json`` records the configuration, and a rerun
into a folder made with another configuration is refused.
"""

from __future__ import annotations

import csv
import io
import json
import warnings
from collections import defaultdict
from collections.abc import Iterable
from pathlib import Path

from mapping import ConfigError, atomic_write_bytes
from merge import METHODS

COLUMNS = (
    "trial",
    "index",
    "scenario",
    "world",
    "world_seed",
    "seed",
    "noise_levels",
    "method",
    "psi_masked_cells",
    "psi_masked_m",
    "psi_cells",
    "psi_m",
    "omega",
    "coverage",
    "psi_true_poses_masked_cells",
    "estimator",
    "merged",
    "placed",
    "align_confidence",
    "align_error_m",
    "align_error_deg",
    "input_psi_masked_cells",
    "input_quality",
    "time_s",
)
#: Columns that measure the machine, not the result; excluded when comparing runs.
TIMING_COLUMNS = ("time_s",)


def _encode(rows: list[dict]) -> bytes:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buf.getvalue().encode("utf-8")


def _sort_key(row: dict) -> tuple:
    """Trial index, then the trial's estimator (twins share an index), then the rule."""
    rank = METHODS.index(row["method"]) if row["method"] in METHODS else len(METHODS)
    return int(row["index"]), row["trial"], rank, row["method"]


class ResultStore:
    """``DIR/trials.csv`` and ``DIR/bench.json``; the only writer of either."""

    def __init__(self, out_dir: Path, config: dict, methods: Iterable[str] = METHODS) -> None:
        self.methods = set(methods)
        self.out_dir = Path(out_dir)
        self.csv_path = self.out_dir / "trials.csv"
        self.config_path = self.out_dir / "bench.json"
        self._check_config(config)
        self.rows: list[dict] = self._read() if self.csv_path.exists() else []

    def _check_config(self, config: dict) -> None:
        if self.config_path.exists():
            try:
                old = json.loads(self.config_path.read_text())
            except (OSError, ValueError) as exc:
                raise ConfigError(f"unreadable benchmark config: {exc}", path=self.config_path) from None
            if old != config:
                diff = sorted(k for k in set(old) | set(config) if old.get(k) != config.get(k))
                raise ConfigError(
                    f"this folder holds results of another configuration (differs in {', '.join(diff)}); "
                    "use another --out, or --fresh to start over",
                    path=self.config_path,
                )
        else:
            atomic_write_bytes(
                self.config_path, (json.dumps(config, indent=2, sort_keys=True) + "\n").encode()
            )

    def _read(self) -> list[dict]:
        """The rows of the whole trials already recorded.

        Atomic writes leave only whole trials; a table edited by hand may not, so
        unparsable rows are an error and incomplete trials are dropped (and rerun).
        """
        try:
            with self.csv_path.open(newline="", encoding="utf-8") as fh:
                reader = csv.DictReader(fh)
                if tuple(reader.fieldnames or ()) != COLUMNS:
                    raise ConfigError(
                        f"unexpected columns {reader.fieldnames}; not a gridmerge trials table",
                        path=self.csv_path,
                    )
                rows = list(reader)
        except (OSError, UnicodeDecodeError, csv.Error) as exc:
            raise ConfigError(f"unreadable trials table: {exc}", path=self.csv_path) from None
        for line, row in enumerate(rows, start=2):
            try:
                _parse(row)
            except (TypeError, ValueError, AttributeError):
                raise ConfigError(
                    f"line {line} is damaged; delete the file or use --fresh", path=self.csv_path
                ) from None
        methods: dict[str, set[str]] = defaultdict(set)
        for row in rows:
            methods[row["trial"]].add(row["method"])
        incomplete = sorted(t for t, m in methods.items() if m != self.methods)
        if incomplete:
            warnings.warn(
                f"{self.csv_path}: dropping {len(incomplete)} incomplete trials, to be run again: "
                f"{', '.join(incomplete)}",
                stacklevel=2,
            )
        return [row for row in rows if row["trial"] not in incomplete]

    @property
    def done(self) -> set[str]:
        return {row["trial"] for row in self.rows}

    def add_trial(self, rows: Iterable[dict]) -> None:
        """Add one finished trial's rows and rewrite the table atomically."""
        rows = [{k: row[k] for k in COLUMNS} for row in rows]
        keys = {row["trial"] for row in rows}
        if keys & self.done:
            raise AssertionError(f"trial {sorted(keys & self.done)} recorded twice")
        self.rows.extend(rows)
        self.rows.sort(key=_sort_key)
        atomic_write_bytes(self.csv_path, _encode(self.rows))


def _parse(row: dict) -> dict:
    """A row with its numbers parsed (raises on a damaged row)."""
    out = dict(row)
    for k in (
        "psi_masked_cells",
        "psi_masked_m",
        "psi_cells",
        "psi_m",
        "omega",
        "coverage",
        "psi_true_poses_masked_cells",
        "time_s",
    ):
        out[k] = float(row[k])
    out["merged"] = bool(int(row["merged"]))
    out["placed"] = tuple(bool(int(v)) for v in row["placed"].split(";")) if row["placed"] else ()
    for k in ("align_confidence", "align_error_m", "align_error_deg"):
        out[k] = tuple(float(v) for v in row[k].split(";")) if row[k] else ()
    out["index"] = int(row["index"])
    out["noise"] = tuple(float(v) for v in row["noise_levels"].split(";"))
    out["inputs_psi"] = tuple(float(v) for v in row["input_psi_masked_cells"].split(";"))
    out["inputs_quality"] = tuple(
        float("nan") if v == "" else float(v) for v in row["input_quality"].split(";")
    )
    return out


def read_rows(csv_path: Path) -> list[dict]:
    """The rows of a trials table, numbers parsed (for the summary and plots)."""
    with Path(csv_path).open(newline="", encoding="utf-8") as fh:
        return [_parse(row) for row in csv.DictReader(fh)]
