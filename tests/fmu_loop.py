"""Test helpers: open an FMU through fmpy's low-level API with a capturing logger, and run the
controller + plant loop under a Jacobi master (at t_k read every output, set every input, step
every FMU), the fixed-step algorithm of FMI tools; plus the same loop on the plain Python
objects, for comparisons."""
from __future__ import annotations

import contextlib
import os
import shutil

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, fmi2CallbackFunctions,
                       fmi2CallbackLoggerTYPE)
from fmpy import calloc, free

TS = 15.0
#: controller outputs recorded at every sample (solve_time_s is timing and never compared)
CTRL_OUTS = ("u", "u_nominal", "y_nominal", "y_target", "u_tube_lower", "u_tube_upper", "y_tube_lower",
             "y_tube_upper")


class Slave:
    """One instantiated FMU: ``f`` (fmpy FMU2Slave), ``vr`` (name -> value reference), ``messages``
    ((status, category, text) tuples) of this instance only.

    The logger is a plain ctypes callback: fmpy's printf proxy (``instantiate_fmu``) keeps one
    global target, so with several instances every message would reach the last one's logger.
    The text is therefore the raw format string the FMU sent (``%%`` for a literal ``%``)."""

    _count = 0

    def __init__(self, path, params=None, stop=3000.0, init=True, start=0.0):
        self.md = read_model_description(path)
        self.unz = extract(path)
        self.messages = []
        Slave._count += 1
        self.f = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unz,
                           modelIdentifier=self.md.coSimulation.modelIdentifier,
                           instanceName=f"{self.md.coSimulation.modelIdentifier}_{Slave._count}")
        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(lambda env, name, status, cat, msg: self.messages.append(
            (status, cat.decode() if cat else "", msg.decode())))
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self._callbacks = cb  # kept alive as long as the instance
        self.f.instantiate(callbacks=cb, loggingOn=True)
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.types = {v.name: v.type for v in self.md.modelVariables}
        self.f.setupExperiment(startTime=start, stopTime=stop)
        self.set(params or {})
        if init:
            self.f.enterInitializationMode()
            self.f.exitInitializationMode()

    def set(self, values: dict) -> None:
        for name, value in values.items():
            setter = {"Real": self.f.setReal, "Integer": self.f.setInteger, "Boolean": self.f.setBoolean,
                      "String": self.f.setString}[self.types[name]]
            setter([self.vr[name]], [value])

    def get(self, name):
        getter = {"Real": self.f.getReal, "Integer": self.f.getInteger, "Boolean": self.f.getBoolean,
                  "String": self.f.getString}[self.types[name]]
        v = getter([self.vr[name]])[0]
        return v.decode() if isinstance(v, bytes) else v

    def reals(self, names):
        return self.f.getReal([self.vr[n] for n in names])

    def errors(self):
        return [m for s, c, m in self.messages if c == "logStatusError"]

    def close(self):
        try:
            self.f.terminate()
        finally:
            self.f.freeInstance()
            shutil.rmtree(self.unz, ignore_errors=True)


@contextlib.contextmanager
def slaves(*specs):
    """Context manager over several ``Slave(path, **kw)``: ``specs`` are (path, kw) pairs."""
    opened = []
    try:
        for path, kw in specs:
            opened.append(Slave(path, **kw))
        yield opened
    finally:
        for s in opened:
            s.close()


def jacobi_loop(plant: Slave, ctrl: Slave, steps: int, refs, plant_outs=("y",), t0=0.0):
    """Run ``steps`` samples; ``refs(k)`` is the setpoint of u_k (set before doStep(t_{k-1})).
    Returns a dict of arrays: y, and the CTRL_OUTS, each row at t_k (k = 0 .. steps - 1), plus
    the plant outputs ``plant_outs`` and x_hat."""
    n = sum(1 for name in ctrl.vr if name.startswith("x_hat_") and name[6:].isdigit())
    rows = {name: [] for name in (*plant_outs, *CTRL_OUTS, "x_hat", "solver_status", "certified")}
    for k in range(steps):
        t = t0 + k * TS
        p_out = plant.reals(plant_outs)
        c_out = ctrl.reals(CTRL_OUTS)
        for name, v in zip(plant_outs, p_out):
            rows[name].append(v)
        for name, v in zip(CTRL_OUTS, c_out):
            rows[name].append(v)
        rows["x_hat"].append(ctrl.reals([f"x_hat_{i}" for i in range(1, n + 1)]))
        rows["solver_status"].append(ctrl.get("solver_status"))
        rows["certified"].append(ctrl.get("certified"))
        ctrl.f.setReal([ctrl.vr["y"], ctrl.vr["y_ref"]], [p_out[0], refs(k + 1)])
        plant.f.setReal([plant.vr["u"]], [c_out[0]])
        ctrl.f.doStep(t, TS)
        plant.f.doStep(t, TS)
    return {k: np.array(v) for k, v in rows.items()}


def python_loop(controller, plant_step, plant_y, steps: int, refs):
    """The same loop on plain objects: ``controller`` an OutputFeedbackController already built
    with y_ref0 = refs(0); ``plant_step(u)`` advances the plant, ``plant_y()`` reads y."""
    rows = {name: [] for name in ("y", *CTRL_OUTS, "x_hat")}
    r = controller.control(refs(0))
    for k in range(steps):
        y = plant_y()
        rows["y"].append(y)
        for name in CTRL_OUTS:
            rows[name].append(float(np.asarray(getattr(r, name)).reshape(-1)[0]))
        rows["x_hat"].append(np.asarray(r.x_hat, float))
        u = rows["u"][-1]
        controller.observe(y)
        r = controller.control(refs(k + 1))
        plant_step(u)
    return {k: np.array(v) for k, v in rows.items()}


def children() -> list[int]:
    """PIDs of this process's live (non-zombie) child processes, from /proc."""
    out = []
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            with open(f"/proc/{pid}/stat") as fh:
                stat = fh.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(stat[1]) == os.getpid() and stat[0] != "Z":
            out.append(int(pid))
    return out
