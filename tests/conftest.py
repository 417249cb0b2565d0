"""Shared test helpers: free loopback ports and flying real sessions through `asmc-gcs fly`."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gcs.processes import parse_stats


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def port_overrides() -> list[str]:
    """--set arguments giving one vehicle its own free HIL, GCS and API ports."""
    hil, gcs, api = free_udp_port(), free_udp_port(), free_udp_port()
    return ["--set", f"links.hil_port={hil}", "--set", f"links.gcs_port={gcs}", "--set", f"links.api_port={api}"]


def fly(tmp_path: Path, *args: str, timeout: float = 240.0) -> tuple[subprocess.CompletedProcess, dict]:
    """Run `asmc-gcs fly --json` and return the process and its JSON result."""
    cmd = [sys.executable, "-m", "gcs", "fly", "--json", "--output-dir", str(tmp_path), *port_overrides(), *args]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    try:
        result = json.loads(proc.stdout.strip().splitlines()[-1])
    except (IndexError, json.JSONDecodeError):
        result = {}
    return proc, result


def read_csv(path: Path) -> dict[str, np.ndarray]:
    with open(path) as f:
        names = f.readline().strip().split(",")
    arr = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {n: arr[:, i] for i, n in enumerate(names)}


def read_stats(log_path: Path) -> dict[str, float | int | str]:
    """The last `stats k=v ...` line a simulator or controller prints when it ends (gcs.processes.parse_stats)."""
    stats = parse_stats(Path(log_path).read_text())
    if not stats:
        raise AssertionError(f"no stats line in {log_path}")
    return stats


@pytest.fixture
def run_dir_of():
    def _get(result: dict) -> Path:
        assert "run_dir" in result, result
        return Path(result["run_dir"])

    return _get
