"""Run a CasADi nlpsol in a forked worker process with a wall-time limit.

FATROP 1.1.8 (as shipped in CasADi 3.8.2) was observed to never return on some FHOCP instances
(restoration phase / diverging first steps), and it has no wall-time option; a CasADi call cannot
be interrupted from Python. The worker holds the already-built solver (inherited by fork, nothing
is pickled but the numeric arguments and results); if it does not answer within ``timeout_s`` it
is killed, the call reports a timeout, and a fresh worker is forked on the next call. Arguments
that never change (the bounds) are handed over once at fork time; each call ships only the
initial guess and the parameters. Measured cost per call: about 1 ms on the 2-core machine (N = 10).
"""
from __future__ import annotations

import logging
import multiprocessing as mp

import numpy as np

log = logging.getLogger(__name__)


def _serve(solver, fixed_args, conn) -> None:  # pragma: no cover - runs in the child process
    while True:
        try:
            args = conn.recv()
        except (EOFError, OSError):
            return
        try:
            res = solver(**fixed_args, **args)
            st = solver.stats()
            out = {"x": np.asarray(res["x"], float).ravel(), "f": float(res["f"])}
            stats = {"success": bool(st.get("success", False)), "return_status": str(st.get("return_status", "")),
                     "iter_count": int(st.get("iter_count", 0) or 0)}
            conn.send((out, stats))
        except Exception as exc:  # noqa: BLE001 - report any solver error to the parent
            conn.send((None, {"success": False, "return_status": f"error: {exc}", "iter_count": 0}))


class WatchdogSolver:
    def __init__(self, solver, timeout_s: float, fixed_args: dict | None = None) -> None:
        """``fixed_args``: solver arguments that never change (e.g. the bounds), held by the
        worker so that each call only ships what does change."""
        self.solver, self.timeout_s = solver, float(timeout_s)
        self.fixed_args = {k: np.asarray(v, float) for k, v in (fixed_args or {}).items()}
        self.kills = 0
        self._proc = None
        self._conn = None
        self._start()

    def _start(self) -> None:
        ctx = mp.get_context("fork")
        parent, child = ctx.Pipe()
        proc = ctx.Process(target=_serve, args=(self.solver, self.fixed_args, child), daemon=True)
        proc.start()
        child.close()
        self._proc, self._conn = proc, parent

    def __call__(self, **args):
        """(result dict with x, f; stats dict) or (None, stats) on error or timeout."""
        if self._proc is None or not self._proc.is_alive():
            self._start()
        self._conn.send({k: np.asarray(v, float) for k, v in args.items()})
        if self._conn.poll(self.timeout_s):
            try:
                return self._conn.recv()
            except (EOFError, OSError):
                pass
        self.kills += 1
        log.warning("solver worker did not answer within %.3f s: killed (%d so far)", self.timeout_s, self.kills)
        self.close()
        return None, {"success": False, "return_status": f"timeout {self.timeout_s:g} s", "iter_count": 0}

    def close(self) -> None:
        if self._proc is not None:
            self._proc.kill()
            self._proc.join(timeout=5)
            self._conn.close()
        self._proc, self._conn = None, None

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass
