"""Fixed-column binary time-series logs, cheap enough for the 200 Hz loop.

Format: one ASCII header line `ASMCLOG1 <json list of column names>\\n`, then little-endian float64 records of
exactly that many columns. Rows are buffered and written at least every `flush_rows` rows; the controller and
the simulator set it from `run.log_flush_ms` (100 ms) of *simulated* time at the control rate (20 rows), so a
`kill -9` loses at most 100 ms of flight, in lockstep as in real time (in lockstep that is a few ms of wall
time). A partial trailing record (killed mid-write) is ignored by the reader; `binlog_info` says how many
whole rows there are, the last `t_s` and how many bytes of a cut record were dropped.
A logging failure never stops the process that logs (a full disk, EIO, a log path on /dev/full): the first
OSError (at open, a header or a flush) is kept in `error`, said once on stderr, and the writer stops writing; the
rows it could not write are counted in `rows_lost` and the flight goes on (the controller also sends a
STATUSTEXT). What reached the file stays readable: a cut last record is dropped by the reader.
Formatting floats as CSV text in the loop would cost more than the whole control law; `gcs` turns these logs
into `telemetry.csv` after the flight.
"""

from __future__ import annotations

import json
import struct
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # the writer runs in the controller, which needs no numpy (its start-up: issue 15)
    import numpy as np

MAGIC = b"ASMCLOG1 "


class BinLogWriter:
    """Append rows of floats; `write_row` costs about a microsecond. Never raises OSError (module docstring)."""

    def __init__(self, path: str | Path, columns: list[str], flush_rows: int = 20, who: str = "binlog"):
        self.columns = list(columns)
        self.path = str(path)
        self.who = who
        self._struct = struct.Struct(f"<{len(self.columns)}d")
        self._buf: list[bytes] = []
        self._flush_rows = max(1, int(flush_rows))
        self.rows = 0
        self.rows_lost = 0  # rows dropped after a write error
        self.errors = 0  # OSErrors met (the writer stops at the first)
        self.error: OSError | None = None
        self._file: Any = None
        try:
            self._file = open(path, "wb")  # noqa: SIM115 - closed in close()
            self._file.write(MAGIC + json.dumps(self.columns).encode() + b"\n")
            self._file.flush()
        except OSError as e:
            self._failed(e)

    @property
    def failed(self) -> bool:
        return self.error is not None

    def _failed(self, e: OSError) -> None:
        self.errors += 1
        if self.error is None:
            self.error = e
            print(f"{self.who}: cannot write the log {self.path}: {e.strerror or e}; going on without it",
                  file=sys.stderr, flush=True)
        self.rows_lost += len(self._buf)
        self._buf.clear()
        f, self._file = self._file, None
        if f is not None:
            try:
                f.close()
            except OSError:
                pass

    def write_row(self, row) -> None:
        self.rows += 1
        if self._file is None:
            self.rows_lost += 1
            return
        self._buf.append(self._struct.pack(*row))
        if len(self._buf) >= self._flush_rows:
            self.flush()

    def flush(self) -> None:
        if self._buf and self._file is not None:
            try:
                self._file.write(b"".join(self._buf))
                self._file.flush()
            except OSError as e:
                self._failed(e)
                return
            self._buf.clear()

    def close(self) -> None:
        if self._file is not None:
            self.flush()
            f, self._file = self._file, None
            if f is not None:
                try:
                    f.close()
                except OSError as e:  # the last buffered bytes
                    self._failed(e)

    def as_dict(self) -> dict[str, int]:
        """log_rows, log_rows_lost, log_errors (the stats line)."""
        return {"log_rows": self.rows, "log_rows_lost": self.rows_lost, "log_errors": self.errors}


def _parse(path: str | Path) -> tuple[list[str], np.ndarray, int]:
    """(columns, rows x columns array, bytes of a cut last record that were dropped)."""
    import numpy as np

    data = Path(path).read_bytes()
    nl = data.find(b"\n")
    if not data.startswith(MAGIC) or nl < 0:
        what = "empty" if not data else "not an asmc-link binary log"
        raise ValueError(f"{path}: {what} (expected a header line {MAGIC!r}...)")
    columns = json.loads(data[len(MAGIC):nl].decode())
    body = data[nl + 1:]
    width = 8 * len(columns)
    partial = len(body) % width
    arr = np.frombuffer(body[:len(body) - partial], dtype="<f8").reshape(-1, len(columns))
    return columns, arr, partial


def read_binlog(path: str | Path) -> dict[str, np.ndarray]:
    """Columns by name; a truncated last record (the writer was killed mid-write) is dropped."""
    columns, arr, _ = _parse(path)
    return {name: arr[:, i].copy() for i, name in enumerate(columns)}


def binlog_info(path: str | Path) -> dict:
    """What a log holds, for a run's outcome.json and for checking a log cut by a kill: ``rows`` (whole
    records), ``columns``, ``partial_bytes`` (of a cut last record, dropped), ``t_first_s`` / ``t_last_s``
    (None without rows or without a ``t_s`` column)."""
    columns, arr, partial = _parse(path)
    t = arr[:, columns.index("t_s")] if "t_s" in columns and len(arr) else None
    return {"rows": int(arr.shape[0]), "columns": len(columns), "partial_bytes": int(partial),
            "t_first_s": None if t is None else float(t[0]), "t_last_s": None if t is None else float(t[-1])}


def main(argv: list[str] | None = None) -> int:
    """`python -m asmc_link.common.binlog FILE...`: one JSON line per log (rows, last t_s, cut bytes); status 1 if
    one is unreadable."""
    status = 0
    for path in (sys.argv[1:] if argv is None else argv):
        try:
            print(json.dumps({"path": str(path), **binlog_info(path)}))
        except (OSError, ValueError) as e:
            print(json.dumps({"path": str(path), "error": str(e)}))
            status = 1
    return status


if __name__ == "__main__":
    raise SystemExit(main())
