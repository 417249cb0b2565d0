"""Child processes of the ground station (simulators, controllers, bridges): start them so they die with us,
stop them politely and then firmly, and say how a dead child died ("controller of mambo1 killed by SIGKILL").

Every child treats SIGINT as "stop cleanly": the controller and the bridge also handle SIGTERM, but the
simulator turns only SIGINT (KeyboardInterrupt) into closing its truth log and printing its `stats` line. So
SIGINT is what we send first, and what a child gets when the ground station itself dies (PR_SET_PDEATHSIG):
a ``kill -9`` of `asmc-gcs fly` still leaves complete child logs behind.
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

STOP_GRACE_S = 5.0
STOP_SIGNAL = signal.SIGINT
# Scheduling niceness by role. The simulator and the controller have a 5 ms deadline every step; the bridge
# only forwards telemetry, so on a loaded machine (a fleet on two cores) it yields the CPU to them first.
NICENESS = {"bridge": 5}


def _die_with_parent() -> None:
    """Children get SIGINT (their clean stop) if the ground station dies, even by SIGKILL (Linux prctl
    PR_SET_PDEATHSIG)."""
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, STOP_SIGNAL)
    except OSError:
        pass


def _preexec(nice: int):
    def setup() -> None:
        _die_with_parent()
        if nice:
            os.nice(nice)
    return setup


def signal_name(rc: int | None) -> str | None:
    """'SIGKILL' for a return code of -9 (Popen's "killed by signal 9"), None for a normal exit."""
    if rc is None or rc >= 0:
        return None
    try:
        return signal.Signals(-rc).name
    except ValueError:
        return f"signal {-rc}"


def parse_stats(text: str) -> dict[str, float | int | str]:
    """The last ``stats k=v ...`` line of a child's log (``text``, the log's contents) as a dict: integers as
    int, other numbers (also nan, inf) as float, anything else as str. Empty if the log has no stats line
    (the child has not ended yet, or was killed by a signal)."""
    for line in reversed(text.splitlines()):
        if line.startswith("stats "):
            break
    else:
        return {}
    out: dict[str, float | int | str] = {}
    for kv in line.split()[1:]:
        k, _, v = kv.partition("=")
        try:
            out[k] = int(v)
        except ValueError:
            try:
                out[k] = float(v)
            except ValueError:
                out[k] = v
    return out


@dataclass
class Child:
    """One child process: ``name`` is its role (controller, bridge, simulator), ``vehicle`` whose it is, and
    ``argv`` its module and arguments, so a dead child can be started again exactly as it was."""

    name: str
    proc: subprocess.Popen
    log_path: Path
    vehicle: str | None = None
    module: str = ""
    args: list[str] = field(default_factory=list)
    stdout: object = None

    @property
    def label(self) -> str:
        """'controller of mambo1' (or just the role when the vehicle is not known)."""
        return f"{self.name} of {self.vehicle}" if self.vehicle else self.name

    def last_error(self) -> str:
        try:
            lines = [ln for ln in self.log_path.read_text(errors="replace").splitlines()
                     if ln.strip() and not ln.startswith(("stats ", "asmc-controller: mambo"))]
        except OSError:
            return ""
        return lines[-1] if lines else ""

    def exit_line(self) -> str:
        """How the child ended, one line: 'controller of mambo1 killed by SIGKILL' or 'simulator of mambo1
        exited with status 1: <its last error line>' (a child killed by a signal wrote no last words, so
        none are quoted)."""
        rc = self.proc.poll()
        if rc is None:
            return f"{self.label} is running (pid {self.proc.pid})"
        sig = signal_name(rc)
        if sig is not None:
            return f"{self.label} killed by {sig}"
        err = self.last_error()
        return f"{self.label} exited with status {rc}" + (f": {err}" if err else "")

    def record(self) -> dict:
        """What a run directory keeps about the child (outcome.json)."""
        rc = self.proc.poll()
        return {"name": self.name, "vehicle": self.vehicle, "pid": self.proc.pid, "returncode": rc,
                "signal": signal_name(rc), "log": self.log_path.name}


def spawn(name: str, module: str, args: list[str], log_path: Path, stdout=None, vehicle: str | None = None,
          append: bool = False) -> Child:
    """``python -m module args`` with stderr to ``log_path`` (appended to with ``append``: a restarted child
    keeps its predecessor's log above its own). The child runs at ``NICENESS`` of its role."""
    errf = open(log_path, "a" if append else "w")  # noqa: SIM115 - owned by the child
    proc = subprocess.Popen([sys.executable, "-m", module, *args], stdout=stdout, stderr=errf,
                            stdin=subprocess.DEVNULL, preexec_fn=_preexec(NICENESS.get(name, 0)), text=True)
    errf.close()
    return Child(name, proc, log_path, vehicle, module, list(args), stdout)


def respawn(child: Child, args: list[str] | None = None) -> Child:
    """A dead child started again with the same command line (or ``args``), its stderr appended to the same
    log. The caller replaces the old Child with the new one."""
    if child.proc.poll() is None:
        raise RuntimeError(f"{child.label} is still running (pid {child.proc.pid})")
    with open(child.log_path, "a") as f:
        f.write(f"--- {child.exit_line()}; started again\n")
    return spawn(child.name, child.module, child.args if args is None else args, child.log_path,
                 stdout=child.stdout, vehicle=child.vehicle, append=True)


def stop(children: list[Child], sig=STOP_SIGNAL) -> None:
    """Signal every running child (SIGINT: each closes its logs and sockets), SIGKILL whoever is still there
    after the grace period, and reap them all."""
    for c in children:
        if c.proc.poll() is None:
            c.proc.send_signal(sig)
    deadline = time.monotonic() + STOP_GRACE_S
    for c in children:
        try:
            c.proc.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            c.proc.kill()
            c.proc.wait()
