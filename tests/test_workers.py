"""Worker processes of fmu_controller.workers.process_pool end with the command that started
them: when the block raises (Ctrl-C), when the parent is killed outright, and for
``rnnmpc identify`` stopped with SIGTERM."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fmu_controller.workers import process_pool

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="process checks read /proc")

#: seconds a worker may take to notice a dead parent (poll period 0.5 s, plus start-up slack)
GONE_WITHIN_S = 5.0


def _sleeper(folder: str, seconds: float) -> int:
    """A long task that first records its process id."""
    Path(folder, f"{os.getpid()}.pid").write_text("")
    time.sleep(seconds)
    return os.getpid()


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"     # a zombie has ended


def _wait_for_pids(folder: Path, count: int, timeout: float = 60.0) -> list[int]:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        pids = [int(p.stem) for p in folder.glob("*.pid")]
        if len(pids) >= count:
            return pids
        time.sleep(0.1)
    raise AssertionError(f"{count} workers did not start within {timeout} s")


def _children(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid and fields[0] != "Z":
                out.append(int(d.name))
    return out


def _gone(pids: list[int], within: float = GONE_WITHIN_S) -> list[int]:
    end = time.monotonic() + within
    while time.monotonic() < end and any(_alive(p) for p in pids):
        time.sleep(0.05)
    return [p for p in pids if _alive(p)]


def test_interrupt_inside_the_block_terminates_running_workers(tmp_path):
    t0 = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        with process_pool(2) as ex:
            futs = [ex.submit(_sleeper, str(tmp_path), 60.0) for _ in range(4)]
            pids = _wait_for_pids(tmp_path, 2)
            raise KeyboardInterrupt
    assert time.monotonic() - t0 < 30.0             # not the 60 s of the running tasks
    assert _gone(pids) == []
    assert all(f.cancelled() or f.done() for f in futs)


def test_workers_end_when_their_parent_is_killed(tmp_path):
    script = (
        "import sys, time\n"
        "from fmu_controller.workers import process_pool\n"
        "from tests.test_workers import _sleeper\n"
        "with process_pool(2) as ex:\n"
        f"    futs = [ex.submit(_sleeper, {str(tmp_path)!r}, 120.0) for _ in range(2)]\n"
        "    time.sleep(120)\n")
    root = Path(__file__).resolve().parents[1]
    proc = subprocess.Popen([sys.executable, "-c", script], cwd=root)
    try:
        pids = _wait_for_pids(tmp_path, 2)
        proc.send_signal(signal.SIGKILL)             # no Python clean-up in the parent at all
        proc.wait(10)
        assert _gone(pids) == []
    finally:
        if proc.poll() is None:
            proc.kill()


def test_identify_stopped_with_sigterm_leaves_no_worker(tmp_path):
    data = tmp_path / "d.csv"
    exe = Path(sys.executable).with_name("rnnmpc")
    subprocess.run([str(exe), "data", "--out", str(data), "--samples", "3000", "--seed", "1"], check=True,
                   capture_output=True)
    proc = subprocess.Popen([str(exe), "identify", "--data", str(data), "--out", str(tmp_path / "m.json"),
                             "--starts", "2", "--workers", "2"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        end, kids = time.monotonic() + 60.0, []
        while time.monotonic() < end and len(kids) < 2:
            kids = [k for k in _children(proc.pid) if "spawn_main" in Path(f"/proc/{k}/cmdline").read_text()]
            time.sleep(0.2)
        assert len(kids) >= 2, "identify did not start its two workers"
        time.sleep(3.0)                              # the workers are inside their starts now
        proc.send_signal(signal.SIGTERM)
        proc.wait(30)
        assert _gone(kids) == []
        assert not (tmp_path / "m.json").exists()    # nothing written over --out
    finally:
        if proc.poll() is None:
            proc.kill()
