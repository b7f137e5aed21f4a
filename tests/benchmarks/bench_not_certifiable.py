"""`rnnmpc identify` on data that cannot give a certifiable model, with more starts or larger
models than the fast test (tests/test_rnn_not_certifiable.py) affords.

  python tests/benchmarks/bench_not_certifiable.py [--keep DIR] [-- IDENTIFY_OPTIONS ...]

The data: the test's :func:`drifting_data` (the pH plant of ``rnnmpc data``, 2400 samples,
seed 3, plus a 5 pH output drift at pole 0.9997 the input does not drive), written as CSV.
Runs ``rnnmpc identify`` on it with IDENTIFY_OPTIONS (default: the test's small settings with
``--starts 4``) over an existing file at --out, and prints one row per candidate (seed, round,
validation and test fit, screen verdict, the slow mode and its input reach), the exit code, the
exit line, whether --out is untouched and nothing else was written, and wall / CPU seconds.
The claim: exit 1 with a screen reason (not the fit floor) and --out untouched.
"""
from __future__ import annotations

import argparse
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]

from plant_models.datagen import to_csv_text  # noqa: E402
from test_rnn_not_certifiable import SMALL, drifting_data  # noqa: E402

START = re.compile(r"start seed (\d+)( \(certifiability round (\d+)\))?: val fit (-?[\d.]+) %, test fit (-?[\d.]+) %, "
                   r"screen (PASS|FAIL)(.*)$")
SLOW = re.compile(r"slow mode lambda = ([-\d.+j]+) .*?input reach ([\d.e+-]+)")


def _with_starts(opts: list[str], starts: int) -> list[str]:
    i = opts.index("--starts")
    return opts[:i + 1] + [str(starts)] + opts[i + 2:]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--keep", help="folder for the data and --out (default: a temporary folder)")
    ap.add_argument("identify", nargs=argparse.REMAINDER, help="options for rnnmpc identify (after --)")
    a = ap.parse_args()
    opts = [x for x in a.identify if x != "--"] or _with_starts(SMALL, 4)
    work = Path(a.keep) if a.keep else Path(tempfile.mkdtemp(prefix="not_certifiable_"))
    work.mkdir(parents=True, exist_ok=True)
    data, out_dir = work / "drift.csv", work / "out"
    data.write_text(to_csv_text(drifting_data()))
    out_dir.mkdir(exist_ok=True)
    out = out_dir / "model.json"
    out.write_text("previous model\n")
    mtime = out.stat().st_mtime_ns
    cmd = [str(Path(sys.executable).with_name("rnnmpc")), "identify", "--data", str(data), "--out", str(out)] + opts
    print("command:", " ".join(cmd[1:]))
    t0, c0 = time.perf_counter(), resource.getrusage(resource.RUSAGE_CHILDREN)
    p = subprocess.run(cmd, capture_output=True, text=True)
    wall, c1 = time.perf_counter() - t0, resource.getrusage(resource.RUSAGE_CHILDREN)
    print(f"{'seed':>4} {'round':>5} {'val fit %':>9} {'test fit %':>10}  screen  slow mode (input reach)  reason")
    for line in p.stderr.splitlines():
        m = START.search(line)
        if m:
            s = SLOW.search(m.group(7))
            slow = f"{s.group(1)} ({s.group(2)})" if s else "-"
            why = m.group(7).split(": ", 1)[1].split(";")[0][:60] if ": " in m.group(7) else ""
            print(f"{m.group(1):>4} {m.group(3) or '0':>5} {m.group(4):>9} {m.group(5):>10}  {m.group(6):6s}  "
                  f"{slow:22s}  {why}")
    last = [ln for ln in p.stderr.splitlines() if ln.startswith("rnnmpc identify:")]
    print("exit code:", p.returncode)
    print("exit line:", last[-1] if last else "(none)")
    untouched = out.read_text() == "previous model\n" and out.stat().st_mtime_ns == mtime
    others = sorted(x.name for x in out_dir.iterdir() if x.name != "model.json")
    print(f"--out untouched: {untouched}; other files in its folder: {others or 'none'}")
    cpu = (c1.ru_utime + c1.ru_stime) - (c0.ru_utime + c0.ru_stime)
    print(f"wall {wall:.1f} s, CPU {cpu:.1f} s (identify and its worker processes)")
    ok = p.returncode == 1 and untouched and not others and bool(last) and "fit floor" not in last[-1]
    print("claim (exit 1, screen reason, nothing written):", "holds" if ok else "DOES NOT HOLD")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
