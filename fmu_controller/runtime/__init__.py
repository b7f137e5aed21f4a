"""Runtime of the certified RNN tube NMPC (numpy + casadi only; never imports cvxpy).

Modules (paper labels in each docstring):
- data        ControllerData: every design quantity the runtime needs, normalised units
- terminal    closed-form gamma_f(x_bar, u_bar) (Step 3f / opt:terminal_ingredients)
- setpoint    equilibrium, admissibility (ass:output_reference_constr), gamma_f, static cert.
- observer    eq:observer_dynamics with physical-unit I/O
- static_law  eq:control_law_tracking with its certificate status
- fhocp       opt:NMPC as a stage-ordered SX NLP, and the same constraints in numpy
- nmpc        tube NMPC: FATROP then IPOPT, acceptance check, fallback (eq:control_law_aux)
- controller  observer + NMPC / static law in physical units: what the FMU adapter calls
- baseline    plain CasADi Opti + IPOPT formulation of the same FHOCP (benchmark reference)
- bench       closed-loop benchmark (RNN plant, bounded disturbances, setpoint changes)
- synthetic   hand-made ControllerData (certified small case; plausible uncertified data)
- status      status strings and codes
"""
from fmu_controller.runtime.data import ControllerData, in_ellipsoid, support  # noqa: F401
