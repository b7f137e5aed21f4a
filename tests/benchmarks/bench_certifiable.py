"""Identification hands the default design a certifiable model: identify (defaults) -> design
(defaults) -> certify, per seed, on one or more data sets; prints a table of test fit,
identification time, tube half-widths and admissible setpoints, and the pass/fail per seed
(pass: identify, design and certify exit 0 and test fit >= --min-fit).

  python tests/benchmarks/bench_certifiable.py [--mat F.mat] [--sqrt] [--seeds 0,1,2,3]
         [--work DIR] [--out F.json] [--min-fit 93]

--mat   a data set in the .mat layout (U_train, Y_train, U_val, Y_val, U_test, Y_test), e.g.
        the public pH set Datasets/PH/Dataset_large.mat of github.com/bonassifabio/SSM-sysid
        (AGPL: keep it outside this repository; pass its path).
--sqrt  data from ``rnnmpc data`` with a second plant setting: --level sqrt, input box
        13.0-16.5 ml/s, uniform output noise 0.02 pH, seed 11 (8000 samples).
Runs the commands one after the other (each identify uses its default 2 worker processes).
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SQRT_DATA = ["--level", "sqrt", "--u-low", "13.0", "--u-high", "16.5", "--noise-y", "0.02",
             "--noise-kind", "uniform", "--seed", "11", "--samples", "8000", "--quiet"]


def rnnmpc(*args: str) -> tuple[int, float, str]:
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-c", "import sys; from fmu_controller.cli import main; sys.exit(main())", *args], capture_output=True, text=True)
    return p.returncode, time.perf_counter() - t0, p.stdout + p.stderr


def step(row: dict, log: Path, name: str, *args: str) -> bool:
    """Run one command, keep its log, record exit code and seconds; False (with the reason) on failure."""
    rc, sec, out = rnnmpc(*args)
    log.write_text(out)
    row.update({f"{name}_rc": rc, f"{name}_s": round(sec, 1)})
    if rc != 0:
        lines = out.strip().splitlines() or ["(no output)"]
        row.update(passed=False, reason=f"{name} exit {rc}: {lines[-1][:200]}")
    return rc == 0


def chain(data: str, seed: int, work: Path, tag: str, min_fit: float) -> dict:
    m, d = work / f"{tag}_m{seed}.json", work / f"{tag}_d{seed}.json"
    row: dict = {"data": tag, "seed": seed}
    if not step(row, work / f"{tag}_id{seed}.log", "identify", "identify", "--data", data, "--out", str(m),
                "--seed", str(seed)):
        return row
    md = json.loads(m.read_text())
    row["test_fit"] = md["metrics"]["test"]["nrmse_fit_percent"]
    row["selected"] = {"seed": md["identification"]["selected_seed"], "round": md["identification"]["selected_round"]}
    row["starts"] = [{k: s.get(k) for k in ("seed", "round", "val_fit", "test_fit", "screen")}
                     for s in md["identification"]["starts"]]
    if not step(row, work / f"{tag}_de{seed}.log", "design", "design", "--model", str(m), "--out", str(d), "--quiet"):
        return row
    dd = json.loads(d.read_text())
    tp, sp = dd["tightening"]["physical"], dd["setpoints"]["physical"]
    row.update(y_tube=tp["y_tube_half_width"][0], u_tube=tp["u_tube_half_width"][0],
               admissible=sp["admissible"], h_o=dd["observer"]["h"], h_c=dd["tube"]["h"])
    if not step(row, work / f"{tag}_ce{seed}.log", "certify", "certify", str(d)):
        return row
    row["passed"] = bool(row["test_fit"] >= min_fit)
    if not row["passed"]:
        row["reason"] = f"test fit {row['test_fit']:.2f} % < {min_fit} %"
    return row


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mat", help="data set in the .mat layout")
    ap.add_argument("--sqrt", action="store_true", help="also: rnnmpc data with the second plant setting")
    ap.add_argument("--seeds", default="0,1,2,3")
    ap.add_argument("--work", help="folder for models, designs and logs (default: a temporary folder)")
    ap.add_argument("--out", help="write the rows as JSON")
    ap.add_argument("--min-fit", type=float, default=93.0)
    a = ap.parse_args()
    work = Path(a.work or tempfile.mkdtemp(prefix="bench_certifiable_"))
    work.mkdir(parents=True, exist_ok=True)
    sets = []
    if a.mat:
        sets.append(("public", a.mat))
    if a.sqrt:
        csv = work / "sqrt.csv"
        rc, _, out = rnnmpc("data", "--out", str(csv), *SQRT_DATA)
        if rc:
            print(out)
            return 2
        sets.append(("sqrt", str(csv)))
    if not sets:
        ap.error("give --mat and/or --sqrt")
    rows = []
    print(f"{'data':7s} {'seed':>4s} {'test fit %':>10s} {'identify s':>10s} {'chosen':>8s} {'y tube +-pH':>11s} "
          f"{'u tube +-ml/s':>13s} {'admissible pH':>15s} {'design s':>8s}  result", flush=True)
    for tag, data in sets:
        for seed in (int(s) for s in a.seeds.split(",")):
            r = chain(data, seed, work, tag, a.min_fit)
            rows.append(r)
            adm = r.get("admissible")
            adm_s = "empty" if adm is None else f"{adm[0]:.2f}-{adm[1]:.2f}"
            ch = r.get("selected")
            print(f"{tag:7s} {seed:4d} {r.get('test_fit', float('nan')):10.2f} {r['identify_s']:10.0f} "
                  f"{'-' if ch is None else str(ch['seed']) + '/' + str(ch['round']):>8s} "
                  f"{r.get('y_tube', float('nan')):11.4f} {r.get('u_tube', float('nan')):13.4f} {adm_s:>15s} "
                  f"{r.get('design_s', float('nan')):8.0f}  {'PASS' if r['passed'] else 'FAIL: ' + r['reason']}",
                  flush=True)
    if a.out:
        Path(a.out).write_text(json.dumps(rows, indent=1))
    print(f"{sum(r['passed'] for r in rows)}/{len(rows)} passed; work folder {work}")
    return 0 if all(r["passed"] for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
