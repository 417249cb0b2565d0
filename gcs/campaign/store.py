"""The campaign database: one SQLite file per campaign directory (``campaign.sqlite``), stdlib sqlite3.

Tables: ``campaign_meta`` (key, value: which campaign file and spec hash the database belongs to) and
``flights`` (one row per finished flight: key, what was flown, outcome, wall time, worker, every metric as a
REAL column and all of them again as JSON). Each row is committed as it arrives, so a kill -9 of the campaign
loses at most the flights in the air; a rerun reads the finished keys and flies only the rest. Optuna's study
(``tune``) lives in the same file under its own tables.
"""

from __future__ import annotations

import json
import sqlite3
import time
from pathlib import Path
from typing import Any

from gcs.campaign.flight import METRIC_COLUMNS

DB_NAME = "campaign.sqlite"
FIELDS = ("flight_key", "scenario", "controller", "seed", "draw", "sampled", "config_hash", "runner", "outcome",
          "reason", "status", "wall_s", "worker", "run_dir", "replay", "kept", "finished_at")


class StoreError(Exception):
    """The database belongs to another campaign, or cannot be opened: one line."""


def db_path(campaign_dir: str | Path) -> Path:
    return Path(campaign_dir) / DB_NAME


class Store:
    """The campaign's SQLite file (one connection, in the driver process only)."""

    def __init__(self, campaign_dir: str | Path):
        self.path = db_path(campaign_dir)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self.db = sqlite3.connect(self.path, timeout=30.0)
            self.db.execute("PRAGMA journal_mode=WAL")
            self.db.execute("CREATE TABLE IF NOT EXISTS campaign_meta (key TEXT PRIMARY KEY, value TEXT)")
            cols = ", ".join(f"m_{c} REAL" for c in METRIC_COLUMNS)
            self.db.execute(
                "CREATE TABLE IF NOT EXISTS flights (flight_key TEXT PRIMARY KEY, scenario TEXT, controller TEXT, "
                "seed INTEGER, draw INTEGER, sampled TEXT, config_hash TEXT, runner TEXT, outcome TEXT, "
                "reason TEXT, status INTEGER, wall_s REAL, worker TEXT, run_dir TEXT, replay TEXT, kept INTEGER, "
                f"finished_at REAL, metrics TEXT, {cols})")
            self.db.commit()
        except sqlite3.Error as e:
            raise StoreError(f"{self.path}: cannot open the campaign database: {e}") from None

    def close(self) -> None:
        self.db.close()

    def meta(self) -> dict[str, str]:
        return dict(self.db.execute("SELECT key, value FROM campaign_meta"))

    def claim(self, spec_hash: str, spec_path: str, spec_name: str, kind: str = "campaign") -> None:
        """Bind the database to this campaign, or refuse if it belongs to another (StoreError)."""
        m = self.meta()
        if m and (m.get("spec_hash") != spec_hash or m.get("kind", "campaign") != kind):
            raise StoreError(f"{self.path} belongs to {m.get('kind', 'campaign')} {m.get('spec_name')!r} "
                             f"({m.get('spec_path')}, spec {m.get('spec_hash')}), not {spec_path} "
                             f"(spec {spec_hash}): use another directory")
        if not m:
            with self.db:
                self.db.executemany("INSERT INTO campaign_meta VALUES (?, ?)",
                                    [("spec_hash", spec_hash), ("spec_path", spec_path), ("spec_name", spec_name),
                                     ("kind", kind), ("created_at", str(time.time()))])

    def done_keys(self) -> set[str]:
        return {r[0] for r in self.db.execute("SELECT flight_key FROM flights")}

    def add(self, row: dict[str, Any]) -> None:
        """One finished flight, committed at once (INSERT OR REPLACE: a key is stored once)."""
        m = row["metrics"]
        vals = [row.get("kept", 1), time.time()]
        base = [row[f] if f != "sampled" else json.dumps(row[f], default=str) for f in FIELDS[:-2]]
        names = ", ".join([*FIELDS, "metrics", *(f"m_{c}" for c in METRIC_COLUMNS)])
        qs = ", ".join("?" * (len(FIELDS) + 1 + len(METRIC_COLUMNS)))
        with self.db:
            self.db.execute(f"INSERT OR REPLACE INTO flights ({names}) VALUES ({qs})",
                            [*base, *vals, json.dumps(m), *(m.get(c) for c in METRIC_COLUMNS)])

    def set_kept(self, keys_kept: dict[str, bool]) -> None:
        with self.db:
            self.db.executemany("UPDATE flights SET kept = ? WHERE flight_key = ?",
                                [(int(v), k) for k, v in keys_kept.items()])

    def rows(self) -> list[dict[str, Any]]:
        """Every flight as a dict (sampled and metrics parsed), in flight-key order."""
        cur = self.db.execute("SELECT * FROM flights ORDER BY flight_key")
        names = [d[0] for d in cur.description]
        out = []
        for r in cur:
            d = dict(zip(names, r, strict=True))
            d["sampled"] = json.loads(d["sampled"])
            d["metrics"] = json.loads(d["metrics"])
            out.append(d)
        return out


def open_existing(campaign_dir: str | Path) -> Store:
    """The store of a campaign directory that has one (StoreError otherwise)."""
    if not db_path(campaign_dir).exists():
        raise StoreError(f"{campaign_dir}: no {DB_NAME} here (not a campaign directory)")
    return Store(campaign_dir)
