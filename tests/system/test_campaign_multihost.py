"""A campaign across machines (issue #11 item 6): a Dask scheduler and a worker on one host, a second worker on
another, stood for by two network namespaces on a veth pair (the harness of test_multihost.py), and the
campaign driven from the scheduler's host with ``--scheduler``. The same file on a LocalCluster gives the same
database rows, metrics to the last bit. Needs root (``ip netns``); skipped with the reason otherwise."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from test_campaign import SMALL, db_rows, stable  # noqa: F401  (the campaign tests' helpers)
from test_multihost import two_hosts  # noqa: F401  (the fixture: two namespaces on a veth pair)

pytest.importorskip("distributed")

SCHED_PORT = 8786


def _campaign(args: list[str], cwd: Path, ns: str | None = None, timeout: float = 240.0):
    cmd = [sys.executable, "-m", "gcs", "campaign", "run", *args, "--no-progress"]
    if ns is not None:
        cmd = ["ip", "netns", "exec", ns, *cmd]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=cwd)


def test_a_campaign_across_two_hosts_gives_the_local_cluster_rows(two_hosts, tmp_path):  # noqa: F811
    h = two_hosts
    spec = tmp_path / "small.yaml"
    spec.write_text(SMALL.format(name="small", seeds=2))
    sched = f"tcp://{h.gcs_addr}:{SCHED_PORT}"
    h.spawn(h.gcs_ns, "scheduler", "distributed.cli.dask_scheduler", "--host", h.gcs_addr, "--port",
            str(SCHED_PORT), "--no-dashboard")
    sched_log = h.workdir / "scheduler.log"
    h.wait(lambda: "Scheduler at" in sched_log.read_text(errors="replace"), 30.0, "the scheduler")
    for ns, addr, name in ((h.gcs_ns, h.gcs_addr, "worker-a"), (h.veh_ns, h.veh_addr, "worker-b")):
        h.spawn(ns, name, "distributed.cli.dask_worker", sched, "--host", addr, "--nworkers", "1",
                "--nthreads", "1", "--no-dashboard", "--name", name)
    for name in ("worker-a", "worker-b"):
        log = h.workdir / f"{name}.log"
        h.wait(lambda log=log: "Registered to" in log.read_text(errors="replace"), 30.0, f"{name} to register")

    remote = _campaign([str(spec), "--scheduler", sched, "--dir", str(tmp_path / "remote")], tmp_path, h.gcs_ns)
    assert remote.returncode == 0, remote.stderr[-3000:] + h.logs()
    local = _campaign([str(spec), "--workers", "1", "--dir", str(tmp_path / "local")], tmp_path)
    assert local.returncode == 0, local.stderr[-3000:]

    rows_remote, rows_local = db_rows(tmp_path / "remote"), db_rows(tmp_path / "local")
    assert len(rows_remote) == 4 and [r["outcome"] for r in rows_remote] == ["complete"] * 4
    assert stable(rows_remote) == stable(rows_local)  # lockstep flights: the same metrics on any machine
    hosts = {str(r["worker"]) for r in rows_remote}
    assert any(h.veh_addr in w for w in hosts) and any(h.gcs_addr in w for w in hosts), hosts  # both flew
