"""The campaign engine on Dask distributed: every flight a task (``flight.fly_flight``) with a deterministic
key (the flight key) and ``pure=True``, results written to the store as they complete.

- Cluster: a LocalCluster sized to the machine (one worker process per core, 1 thread each: a flight is two
  more processes, so threads would only fight for the cores), or an existing scheduler (``tcp://HOST:PORT``;
  its workers need asmc-link installed and the campaign directory on a shared path).
- Failures: a task that raises is retried ``retries`` times; a worker killed mid-flight makes the scheduler
  reschedule the task on another worker (``distributed.scheduler.allowed-failures`` deaths, default 3, before
  the flight counts as crashed with KilledWorker). The new attempt kills the old attempt's orphaned processes
  (found by their run directory on the command line) and flies on new ports.
- A row per flight is committed as it arrives: a rerun skips finished keys (resume).
"""

from __future__ import annotations

import logging
import os
import shutil
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from gcs.campaign.flight import fly_flight, kill_flight_processes
from gcs.campaign.spec import Flight
from gcs.campaign.store import Store


class EngineError(Exception):
    """The cluster cannot be reached or started; ``status`` is the exit status (3: unreachable scheduler)."""

    def __init__(self, message: str, status: int = 3):
        super().__init__(message)
        self.status = status


class Engine:
    """A Dask client on a LocalCluster (``scheduler`` None) or on an existing scheduler."""

    def __init__(self, scheduler: str | None = None, n_workers: int | None = None, connect_timeout_s: float = 3.0):
        import dask
        from distributed import Client, LocalCluster

        self.cluster = None
        dask.config.set({"distributed.scheduler.allowed-failures": 3})
        if scheduler:
            try:
                self.client = Client(scheduler, timeout=f"{connect_timeout_s}s")
            except (OSError, TimeoutError, ValueError) as e:
                raise EngineError(f"scheduler {scheduler} unreachable: {str(e).splitlines()[0][:160]}") from None
        else:
            n = n_workers or os.cpu_count() or 1
            try:
                self.cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                            dashboard_address=":0", silence_logs=logging.ERROR)
            except (OSError, TimeoutError) as e:
                raise EngineError(f"cannot start a local Dask cluster: {e}", status=1) from None
            self.client = Client(self.cluster)

    @property
    def n_workers(self) -> int:
        return max(1, len(self.client.scheduler_info(n_workers=-1).get("workers", {})))

    def worker_pids(self) -> dict[str, int]:
        """Worker address -> pid (the process a flight runs in)."""
        return self.client.run(os.getpid)

    def close(self) -> None:
        try:
            self.client.close()
        finally:
            if self.cluster is not None:
                self.cluster.close()

    def __enter__(self) -> Engine:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def submit(self, flight: Flight, campaign_dir: str, timeout_s: float | None, retries: int):
        return self.client.submit(fly_flight, flight, campaign_dir, timeout_s, key=f"flight-{flight.key}",
                                  pure=True, retries=retries)

    def map_flights(self, flights: Iterable[Flight], campaign_dir: str, timeout_s: float | None = None,
                    retries: int = 1, on_row: Callable[[dict], None] | None = None) -> list[dict]:
        """Fly ``flights`` and return their rows as they complete (``on_row`` called for each, in the driver).
        A flight whose task failed for good (an exception after the retries, KilledWorker) gives a row with
        outcome ``crashed`` and the reason."""
        from distributed import as_completed

        futs = {self.submit(f, campaign_dir, timeout_s, retries): f for f in flights}
        rows = []
        for fut in as_completed(list(futs)):
            f = futs[fut]
            try:
                row = fut.result()
            except Exception as e:  # noqa: BLE001 - the flight's failure, recorded, not the campaign's
                row = failed_row(f, campaign_dir, f"{type(e).__name__}: {str(e).splitlines()[0][:200]}"
                                 if str(e) else type(e).__name__)
            fut.release()
            rows.append(row)
            if on_row is not None:
                on_row(row)
        return rows


def failed_row(flight: Flight, campaign_dir: str, reason: str) -> dict[str, Any]:
    """The row of a flight whose task never returned (retries used up)."""
    from gcs.campaign.flight import flat_metrics

    return {"flight_key": flight.key, "scenario": flight.scenario, "controller": flight.controller,
            "seed": flight.seed, "draw": flight.draw, "sampled": dict(flight.sampled), "config_hash": None,
            "runner": flight.runner, "outcome": "crashed", "reason": f"task failed: {reason}", "status": -1,
            "wall_s": None, "worker": None, "run_dir": str(Path(campaign_dir) / "runs" / flight.key),
            "metrics": flat_metrics(None), "replay": flight.replay()}


def run_campaign(engine: Engine | None, flights: list[Flight], store: Store, campaign_dir: str,
                 timeout_s: float | None = None, retries: int = 1, show_progress: bool = True,
                 console=None) -> dict[str, Any]:
    """Fly the flights not yet in the store, committing each row as it arrives; a rich progress bar with done,
    failed and time left. Returns counts. ``engine`` may be None when every flight is already in the store."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    done = store.done_keys()
    todo = [f for f in flights if f.key not in done]
    counts: dict[str, Any] = {"total": len(flights), "already_done": len(flights) - len(todo), "flown": 0,
                              "failed": 0}
    t0 = time.monotonic()
    cols = [TextColumn("campaign"), BarColumn(), TextColumn("{task.completed}/{task.total} done"),
            TextColumn("{task.fields[failed]} failed"), TimeElapsedColumn(), TextColumn("left"),
            TimeRemainingColumn()]
    with Progress(*cols, console=console, disable=not show_progress) as bar:
        task = bar.add_task("campaign", total=len(flights), completed=counts["already_done"], failed=0)

        def on_row(row: dict) -> None:
            store.add(row)
            counts["flown"] += 1
            if row["outcome"] != "complete":
                counts["failed"] += 1
            bar.update(task, advance=1, failed=counts["failed"])

        if todo:
            if engine is None:
                raise EngineError(f"{len(todo)} flights to fly and no engine", status=1)
            engine.map_flights(todo, campaign_dir, timeout_s, retries, on_row)
    counts["wall_s"] = round(time.monotonic() - t0, 3)
    counts["orphans_killed"] = kill_flight_processes(Path(campaign_dir) / "runs")
    return counts


def prune_runs(store: Store, keep: str, worst_n: int, rank_metric: str) -> dict[str, int]:
    """Delete run directories per ``keep``: ``all`` keeps every one; ``failures`` keeps the flights that did
    not complete; ``worst`` keeps those and the ``worst_n`` complete flights with the largest ``rank_metric``
    (CHANNEL.METRIC, e.g. attitude.rmse) per controller."""
    rows = store.rows()
    col = rank_metric.replace(".", "_")
    kept: dict[str, bool] = {}
    if keep == "all":
        kept = {r["flight_key"]: True for r in rows}
    else:
        worst: set[str] = set()
        if keep == "worst":
            for c in {r["controller"] for r in rows}:
                ok = [r for r in rows if r["controller"] == c and r["outcome"] == "complete"
                      and r["metrics"].get(col) is not None]
                ok.sort(key=lambda r: r["metrics"][col], reverse=True)
                worst |= {r["flight_key"] for r in ok[:worst_n]}
        for r in rows:
            kept[r["flight_key"]] = r["outcome"] != "complete" or r["flight_key"] in worst
    removed = 0
    for r in rows:
        if not kept[r["flight_key"]] and r["run_dir"] and Path(r["run_dir"]).exists():
            shutil.rmtree(r["run_dir"], ignore_errors=True)
            removed += 1
    store.set_kept(kept)
    return {"kept": sum(kept.values()), "removed": removed}
