"""Every CLI flag that names a place or a number is checked before any work: a file where a directory is expected
(and the reverse), a parent that is a file, huge counts, seeds beyond 64 bits, NaN and negative timeouts, a
malformed Zenoh endpoint. Each case is the real `python -m gcs` process: exit 2, one line on stderr naming the
flag and what it expected (after argparse's usage block for a type error), no traceback, and nothing started
(no vehicle is needed: the checks come first)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
QUICK = ["--scenario", "hover-short", "--duration", "0.5", "--no-progress"]

# (arguments with FILE: a regular file and DIR: a directory, the flag the one line names, what it says)
CASES = [
    (["fly", *QUICK, "--output-dir", "FILE"], "--output-dir FILE", "expected a directory, it is a file"),
    (["fly", *QUICK, "--output-dir", "FILE/sub"], "--output-dir FILE/sub", "expected a directory it can create"),
    (["fly", *QUICK, "--output-dir", ""], "--output-dir", "expected a directory"),
    (["fly", *QUICK, "--vehicles", "2", "--output-dir", "FILE"], "--output-dir FILE", "expected a directory"),
    (["fly", *QUICK, "--vehicles", "100000"], "--vehicles 100000", "expected N in 1..255"),
    (["fly", *QUICK, "--vehicles", "0"], "--vehicles 0", "expected N in 1..255"),
    (["fly", *QUICK, "--seed", "99999999999999999999"], "--seed 99999999999999999999", "0..2**63-1"),
    (["fly", *QUICK, "--bus", "--zenoh", "bogus"], "--zenoh 'bogus'", "expected a Zenoh endpoint"),
    (["fly", "--scenario", "hover-short", "--duration", "1e308"], "run.duration_s", "expected a number in [0, 86400]"),
    (["compare", *QUICK[:4], "--seeds", "1", "--controllers", "asmc", "--no-plots", "--output-dir", "FILE"],
     "--output-dir FILE", "expected a directory, it is a file"),
    (["compare", *QUICK[:4], "--jobs", "x"], "--jobs", "expected an integer >= 1"),
    (["compare", *QUICK[:4], "--seeds", "99999999999999999999999"], "--seeds", "0..2**63-1"),
    (["report", "DIR", "--output-dir", "FILE"], "--output-dir FILE", "expected a directory, it is a file"),
    (["sim", "--log-dir", "FILE"], "--log-dir FILE", "expected a directory, it is a file"),
    (["sim", "--vehicles", "0"], "--vehicles 0", "expected N in 1..255"),
    (["sim", "--vehicles", "100000"], "--vehicles 100000", "expected N in 1..255"),
    (["sim", "--zenoh", "bogus"], "--zenoh 'bogus'", "expected a Zenoh endpoint"),
    (["record", "--output", "FILE", "--duration", "1"], "--output FILE", "expected a directory, it is a file"),
    (["record", "--output", "FILE/x", "--duration", "1"], "--output FILE/x", "expected a directory it can create"),
    (["export", "DIR", "--mcap", "--output", "DIR"], "--output DIR", "expected a file, it is a directory"),
    (["export", "DIR", "--mcap", "--output", "FILE/x.mcap"], "--output FILE/x.mcap", "FILE is a file"),
    (["certs", "DIR/certs", "--days", "99999999999"], "--days 99999999999", "expected 1..36525"),
    (["campaign", "report", "DIR", "--worst", "-1"], "--worst", "expected an integer >= 0"),
    (["campaign", "export", "DIR", "--csv", "DIR"], "--csv DIR", "expected a file, it is a directory"),
    (["campaign", "export", "DIR", "--parquet", "FILE/x.parquet"], "--parquet FILE/x.parquet", "FILE is a file"),
    (["tune", "--controller", "asmc", "--trials", "0"], "--trials", "expected an integer >= 1"),
    (["tune", "--controller", "asmc", "--duration", "nan"], "--duration", "expected a finite number > 0"),
    (["tune", "--controller", "asmc", "--sampler-seed", "-1"], "--sampler-seed", "expected an integer >= 0"),
    (["tune", "--controller", "asmc", "--seeds", "99999999999999999999999"], "--seeds", "0..2**63-1"),
    (["tune", "--controller", "asmc", "--dir", "FILE", "--duration", "0.5"], "--dir FILE", "it is a file"),
    # --speed has an upper bound with its reason (run.speed's rule): beyond 1000x a step is shorter than the code
    (["fly", *QUICK, "--realtime", "--speed", "5000"], "--speed 5000", "a real-time speed factor in (0, 1000]"),
    (["sim", "--speed", "1e9"], "--speed 1e+09", "expected a real-time speed factor in (0, 1000]"),
    (["fly", *QUICK, "--set", "run.speed=2000"], "run.speed", "expected a number in (0, 1000]"),
]


def _campaign_file(d: Path) -> Path:
    f = d / "c.yaml"
    f.write_text("name: c\nscenarios: [hover-short]\ncontrollers: [asmc]\nseeds: 1\n")
    return f


CAMPAIGN_CASES = [
    (["campaign", "run", "CAMPAIGN", "--dir", "FILE", "--in-process"], "--dir FILE", "it is a file"),
    (["campaign", "run", "CAMPAIGN", "--retries", "-1"], "--retries", "expected an integer >= 0"),
    (["campaign", "run", "CAMPAIGN", "--flight-timeout", "nan"], "--flight-timeout", "expected a finite number > 0"),
    (["campaign", "run", "CAMPAIGN", "--flight-timeout", "-1"], "--flight-timeout", "expected a finite number > 0"),
    (["campaign", "run", "CAMPAIGN", "--workers", "0"], "--workers", "expected an integer >= 1"),
]


def _run(args: list[str], tmp_path: Path) -> subprocess.CompletedProcess:
    (tmp_path / "FILE").write_text("not a directory\n")
    (tmp_path / "DIR").mkdir(exist_ok=True)
    camp = _campaign_file(tmp_path)
    args = [str(camp) if a == "CAMPAIGN" else a for a in args]
    return subprocess.run([sys.executable, "-m", "gcs", *args], cwd=tmp_path, capture_output=True, text=True,
                          timeout=60, env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})


@pytest.mark.parametrize(("args", "flag", "expected"), CASES + CAMPAIGN_CASES,
                         ids=[" ".join(c[0][:1] + [c[1]]) for c in CASES + CAMPAIGN_CASES])
def test_a_bad_flag_is_one_line_and_exit_2(args, flag, expected, tmp_path):
    proc = _run(args, tmp_path)
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert "Traceback" not in proc.stderr, proc.stderr[-3000:]
    assert proc.returncode == 2, f"exit {proc.returncode}: {proc.stderr[-2000:]}"
    if len(lines) > 1:  # argparse's own errors come after its usage block
        assert lines[0].startswith("usage:") and ": error: argument " in lines[-1], proc.stderr
    assert flag in lines[-1] and expected in lines[-1], lines[-1]
    assert not list((tmp_path / "FILE").parent.glob("runs")), "a run directory was written before the check"
