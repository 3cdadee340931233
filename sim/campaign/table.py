"""A campaign's results table: one Parquet row per run, written as each run ends.

The table is a folder of part files, one per run, ``<run_id>.parquet`` (the id of
:attr:`sim.campaign.spec.RunSpec.run_id`), each written to a hidden temporary file
and renamed into place: a campaign killed at any moment leaves only whole rows, and
``--resume`` reads the finished runs' ids from the file names. A folder of Parquet
files is itself a Parquet dataset (``pyarrow.dataset.dataset(folder)``, pandas'
``read_parquet(folder)``, DuckDB's ``read_parquet('folder/*.parquet')``).

Columns (:data:`SCHEMA`): the run's identity (``campaign``, ``run_id``, ``scenario``,
``config``, ``seed``, ``mode``, ``duration_s``, ``parameters`` as JSON), its outcome
(``status`` ``ok`` / ``error`` / ``timeout``, ``error`` one line, ``error_detail`` the
traceback), every metric of ``pcv compare --json`` (:data:`METRIC_COLUMNS`, None in a
failed run's row; ``statuses`` and the per-wheel ``wheels`` as JSON), ``worker``
(host:pid) and ``finished_at``.
"""

from __future__ import annotations

import datetime
import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from allocator.errors import InputError
from allocator.extras import needs_extra
from sim.campaign.spec import RunSpec

with needs_extra("campaign", "sim.campaign.table (the results table)"):
    import pyarrow as pa
    import pyarrow.parquet as pq

#: the metrics of ``pcv compare --json`` (:meth:`allocator.evaluation.run_record.RunRecord.metrics`)
METRIC_COLUMNS = (
    "mean_error_m",
    "rms_error_m",
    "max_error_m",
    "final_error_m",
    "mean_abs_slip",
    "torque_rms_nm",
    "solve_us_p50",
    "solve_us_p99",
    "fallbacks",
    "wall_s",
    "mean_contact_slip_mps",
    "statuses",
    "wheels",
    "slip_excited_fraction",
)
#: the metrics stored as JSON text (nested dicts)
_JSON_COLUMNS = ("statuses", "wheels")
#: the metrics that depend on the run's inputs only (not on the machine's timing):
#: a run repeated anywhere gives them bit-identical
DETERMINISTIC_METRICS = tuple(
    c for c in METRIC_COLUMNS if c not in ("solve_us_p50", "solve_us_p99", "wall_s")
)
STATUSES = ("ok", "error", "timeout")

_FLOATS = pa.list_(pa.float64())
SCHEMA = pa.schema(
    [
        ("campaign", pa.string()),
        ("run_id", pa.string()),
        ("scenario", pa.string()),
        ("config", pa.string()),
        ("seed", pa.int64()),
        ("mode", pa.string()),
        ("duration_s", pa.float64()),
        ("parameters", pa.string()),
        ("status", pa.string()),
        ("error", pa.string()),
        ("error_detail", pa.string()),
        ("mean_error_m", pa.float64()),
        ("rms_error_m", pa.float64()),
        ("max_error_m", pa.float64()),
        ("final_error_m", pa.float64()),
        ("mean_abs_slip", _FLOATS),
        ("torque_rms_nm", _FLOATS),
        ("solve_us_p50", pa.float64()),
        ("solve_us_p99", pa.float64()),
        ("fallbacks", pa.int64()),
        ("wall_s", pa.float64()),
        ("mean_contact_slip_mps", _FLOATS),
        ("statuses", pa.string()),
        ("wheels", pa.string()),
        ("slip_excited_fraction", pa.float64()),
        ("worker", pa.string()),
        ("finished_at", pa.timestamp("ms", tz="UTC")),
    ]
)
_SUFFIX = ".parquet"


def result_row(
    campaign: str,
    spec: RunSpec,
    *,
    metrics: Mapping[str, Any] | None = None,
    status: str = "ok",
    error: str | None = None,
    error_detail: str | None = None,
    worker: str = "",
) -> dict[str, Any]:
    """The row of one run: its identity, its metrics (a finished run) or its error
    (``statuses`` and ``wheels`` dicts here; the table stores them as JSON)."""
    if status not in STATUSES:
        raise InputError("status", f"must be one of {', '.join(STATUSES)}. Got: {status!r}")
    row: dict[str, Any] = {
        "campaign": campaign,
        "run_id": spec.run_id,
        "scenario": spec.scenario,
        "config": spec.config,
        "seed": spec.seed,
        "mode": spec.mode,
        "duration_s": spec.duration,
        "parameters": spec.parameters_json,
        "status": status,
        "error": error,
        "error_detail": error_detail,
        "worker": worker,
        "finished_at": datetime.datetime.now(datetime.UTC),
    }
    for column in METRIC_COLUMNS:
        row[column] = None if metrics is None else metrics.get(column)
    return row


class RunTable:
    """The results table of a campaign in ``folder`` (created on the first write).

    Args:
        folder: the table's folder, e.g. ``results/campaigns/<name>/runs``.
    """

    def __init__(self, folder: str | Path):
        self.folder = Path(folder)

    def done_ids(self) -> set[str]:
        """The ids of the runs in the table (finished or failed)."""
        if not self.folder.is_dir():
            return set()
        return {p.name.removesuffix(_SUFFIX) for p in self.folder.glob(f"*{_SUFFIX}")}

    def write(self, row: Mapping[str, Any]) -> Path:
        """Write one row as its part file, atomically (temporary file, then rename)."""
        self.folder.mkdir(parents=True, exist_ok=True)
        final = self.folder / f"{row['run_id']}{_SUFFIX}"
        partial = self.folder / f".{row['run_id']}{_SUFFIX}.{os.getpid()}.tmp"
        stored = dict(row)
        for column in _JSON_COLUMNS:
            if stored.get(column) is not None:
                stored[column] = json.dumps(stored[column], sort_keys=True)
        pq.write_table(pa.Table.from_pylist([stored], schema=SCHEMA), partial)
        os.replace(partial, final)
        return final

    def rows(self) -> list[dict[str, Any]]:
        """Every row, ordered by scenario, parameters, seed, mode."""
        return read_rows(self.folder)


def table_folder(path: str | Path) -> Path:
    """The folder of part files that ``path`` names: the folder itself, or a campaign's
    results folder holding ``runs/``."""
    path = Path(path)
    if path.is_dir() and not any(path.glob(f"*{_SUFFIX}")) and (path / "runs").is_dir():
        return path / "runs"
    return path


def read_rows(path: str | Path) -> list[dict[str, Any]]:
    """The rows of a table: a folder of part files (or a results folder holding
    ``runs/``), or one Parquet file; ``statuses`` and ``wheels`` decoded from JSON (None
    in a table written before a column existed).

    Raises:
        InputError: nothing there, or a file that is not a results table.
    """
    path = table_folder(path)
    if path.is_dir():
        files = sorted(path.glob(f"*{_SUFFIX}"))
    elif path.is_file():
        files = [path]
    else:
        raise InputError("TABLE", f"no such file or folder: {path}")
    if not files:
        raise InputError("TABLE", f"no Parquet file in {path}")
    tables = []
    for file in files:
        try:
            tables.append(pq.read_table(file))
        except (OSError, pa.ArrowInvalid) as exc:
            raise InputError("TABLE", f"{file}: not a Parquet file ({exc})") from None
    try:
        table = pa.concat_tables(tables, promote_options="default")
    except pa.ArrowInvalid as exc:
        raise InputError("TABLE", f"{path}: part files of different tables ({exc})") from None
    missing = [
        c for c in ("run_id", "scenario", "seed", "mode", "status") if c not in table.schema.names
    ]
    if missing:
        raise InputError("TABLE", f"{path}: not a campaign table (no {', '.join(missing)} column)")
    rows = table.to_pylist()
    for row in rows:
        for column in _JSON_COLUMNS:
            if isinstance(row.get(column), str):
                row[column] = json.loads(row[column])
    rows.sort(key=lambda r: (r["scenario"], r.get("parameters") or "", r["seed"], r["mode"]))
    return rows
