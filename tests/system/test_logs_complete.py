"""Nothing lost, the mechanisms: the binary logs and the tlog writers reach the disk often enough that a
``kill -9`` costs at most 100 ms of flight, and the readers (ours, and pymavlink's mavlogdump.py) accept a
file whose last record the kill cut. The end-to-end kills are in test_process_faults.py."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from test_process_faults import mavlogdump

from asmc_link.common.binlog import BinLogWriter, binlog_info, read_binlog
from asmc_link.common.mavio import mavlink, new_mav, pack
from gcs.station.record import RawTlogWriter
from gcs.station.recorder import FLUSH_VEHICLE_MS, TlogWriter, attitude_time_ms

pytestmark = pytest.mark.faults  # python -m pytest -m faults: the whole fault-injection suite


def _on_disk(path: Path) -> int:
    """Bytes another process would read now (what survives a kill -9 of the writer)."""
    return len(Path(path).read_bytes())


def test_binlog_reader_drops_a_cut_last_record_and_says_so(tmp_path):
    path = tmp_path / "log.bin"
    w = BinLogWriter(path, ["t_s", "x"], flush_rows=20)
    for k in range(45):
        w.write_row((k * 0.005, float(k)))
    w.flush()
    with open(path, "ab") as f:  # the kill fell in the middle of a record
        f.write(b"\x00" * 11)
    cols = read_binlog(path)
    assert len(cols["t_s"]) == 45 and cols["x"][-1] == 44.0
    info = binlog_info(path)
    assert info == {"rows": 45, "columns": 2, "partial_bytes": 11, "t_first_s": 0.0, "t_last_s": 44 * 0.005}
    out = subprocess.run([sys.executable, "-m", "asmc_link.common.binlog", str(path)], capture_output=True, text=True)
    assert out.returncode == 0 and json.loads(out.stdout)["rows"] == 45


def test_binlog_reader_names_an_empty_or_foreign_file(tmp_path):
    (tmp_path / "empty.bin").write_bytes(b"")
    (tmp_path / "other.bin").write_bytes(b"hello\n")
    for name, word in (("empty.bin", "empty"), ("other.bin", "not an asmc-link binary log")):
        with pytest.raises(ValueError, match=word):
            binlog_info(tmp_path / name)
    out = subprocess.run([sys.executable, "-m", "asmc_link.common.binlog", str(tmp_path / "empty.bin")],
                         capture_output=True, text=True)
    assert out.returncode == 1 and "empty" in out.stdout


def test_binlog_writer_is_on_disk_every_flush_period(tmp_path):
    """20 rows = run.log_flush_ms (100 ms) at 200 Hz: at most that many rows are ever only in memory."""
    path = tmp_path / "log.bin"
    w = BinLogWriter(path, ["t_s"], flush_rows=20)
    header = _on_disk(path)
    for k in range(1, 101):
        w.write_row((k * 0.005,))
        rows_on_disk = (_on_disk(path) - header) // 8
        assert k - rows_on_disk < 20
    w.close()


def _attitude(mav, t_ms: int) -> bytes:
    return pack(mav, mav.attitude_encode(t_ms, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0))


def test_tlog_writers_flush_every_100ms_of_vehicle_time_however_fast_it_runs(tmp_path):
    """A lockstep vehicle runs 40x real time: both tlog writers flush on its clock (ATTITUDE time_boot_ms),
    so even frames written within a millisecond of wall time are on disk 100 ms of vehicle time later."""
    mav = new_mav(1, mavlink.MAV_COMP_ID_AUTOPILOT1)
    parser = new_mav(255, 190)
    assert attitude_time_ms(_attitude(mav, 123456)) == 123456
    assert attitude_time_ms(pack(mav, mav.heartbeat_encode(2, 0, 0, 0, 0))) is None
    raw = RawTlogWriter(tmp_path / "raw.tlog")
    parsed = TlogWriter(tmp_path / "parsed.tlog")
    for t_ms in range(0, 1000, 20):  # 50 Hz of vehicle time, written as fast as Python goes
        frame = _attitude(mav, t_ms)
        raw.write_frame(frame)
        parsed.write(parser.parse_char(frame))
        for path in (tmp_path / "raw.tlog", tmp_path / "parsed.tlog"):
            frames_on_disk = _on_disk(path) // (8 + len(frame))
            # frames of at most FLUSH_VEHICLE_MS are only in memory
            assert (t_ms // 20 + 1) - frames_on_disk <= FLUSH_VEHICLE_MS // 20, (path.name, t_ms)
    raw.close()
    parsed.close()
    for path in (tmp_path / "raw.tlog", tmp_path / "parsed.tlog"):
        assert mavlogdump(path) == (0, 50, 980)


def test_mavlogdump_reads_a_tlog_cut_mid_frame(tmp_path):
    mav = new_mav(1, mavlink.MAV_COMP_ID_AUTOPILOT1)
    w = RawTlogWriter(tmp_path / "flight.tlog")
    for t_ms in range(0, 200, 20):
        w.write_frame(_attitude(mav, t_ms))
    w.close()
    data = (tmp_path / "flight.tlog").read_bytes()
    (tmp_path / "cut.tlog").write_bytes(data[:-7])
    assert mavlogdump(tmp_path / "cut.tlog") == (0, 9, 160)
