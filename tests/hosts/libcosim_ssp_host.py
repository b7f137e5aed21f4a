"""Run an SSP package in libcosimpy (libcosim's fixed-step Jacobi algorithm) and write the
trace of plant y and controller u at every step as JSON. Started in its own interpreter by
tests/test_scenario_ssp.py (the FMUs then run the code they bundle).

usage: python libcosim_ssp_host.py LOOP.ssp STEP_S STEPS SETPOINTS.json OUT.json
SETPOINTS.json: [[t_s, y_ref], ...]; before the step from t_k the host overrides the
controller's y_ref with the setpoint of t_(k+1), as the scenario runner does.
"""
import json
import sys
import tempfile
import zipfile

from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimManipulator import CosimManipulator
from libcosimpy.CosimObserver import CosimObserver

ssp, step_s, steps, sp_file, out = sys.argv[1], float(sys.argv[2]), int(sys.argv[3]), sys.argv[4], sys.argv[5]
setpoints = json.load(open(sp_file))
folder = tempfile.mkdtemp(prefix="ssp_host_")
zipfile.ZipFile(ssp).extractall(folder)
ex = CosimExecution.from_ssp_file(ssp_path=folder, step_size=int(round(step_s * 1e9)))
idx = {s.name.decode(): s.index for s in ex.slave_infos()}
vr = {(name, v.name.decode()): v.reference for name, i in idx.items() for v in ex.slave_variables(i)}
obs = CosimObserver.create_last_value()
ex.add_observer(obs)
man = CosimManipulator.create_override()
ex.add_manipulator(man)


def setpoint(t):
    value = setpoints[0][1]
    for ts, y in setpoints:
        if ts <= t + 1e-9:
            value = y
    return value


rows = []
for k in range(steps):
    man.slave_real_values(idx["controller"], [vr["controller", "y_ref"]], [setpoint((k + 1) * step_s)])
    assert ex.step(1)
    y = obs.last_real_values(idx["plant"], [vr["plant", "y"]])[0]
    u = obs.last_real_values(idx["controller"], [vr["controller", "u"]])[0]
    rows.append({"time_s": (k + 1) * step_s, "y": y, "u": u})
json.dump(rows, open(out, "w"))
