"""PhPlant.fmu: FMI 2.0 co-simulation adapter of the pH-neutralisation plant (SPEC §3.3).

A thin pythonfmu wrapper: every number comes from the tested ``plant_models.ph_plant.PhPlant``
object and ``plant_models.noise.NoiseSource``. The module name ``phplant_fmu`` is unique
because pythonfmu imports entry scripts by name into one shared interpreter.

Variables (units and bounds are added to modelDescription.xml by fmu_controller.fmu_build):
  inputs      u (base flow q3), q1 (acid), q2 (buffer)                        [ml/s]
  outputs     y = pH + uniform noise on [-noise_amplitude, noise_amplitude], pH (noise-free),
              h [cm], Wa4, Wb4 [mol/l], u_applied (saturated base flow of the last step) [ml/s]
  parameters  u0, noise_amplitude (default 0.01 pH, as in the paper), noise_seed, u_min, u_max,
              max_substep_s, level_model ("power" | "sqrt" | "constant"); all fixed: a set after
              initialization is logged (logStatusWarning) and ignored.

Semantics. At exitInitializationMode the plant is put at the exact steady state of the
saturated u0 with the current q1, q2 (u0 outside [u_min, u_max] is saturated like u, with a
warning), and the first noise sample is drawn. doStep(t, h) accepts any h > 0, holds u, q1, q2
constant over [t, t + h) and integrates with ceil(h / max_substep_s) RK4 sub-steps; the outputs
then belong to t + h, with one fresh noise sample per communication point (reproducible from
noise_seed). Outputs depend on the state only (no direct feedthrough): at t_k the master reads y_k,
sets u_k, then steps.

Bad values never raise (a Python exception is fmi2Fatal and kills the instance): a NaN, infinite or
negative flow, a step size that is not finite and > 0, a communication point other than the
expected time, a step past stopTime, doStep before initialization, or an invalid parameter (kept
from exitInitializationMode) make doStep log the reason (logStatusError) and return False, i.e.
fmi2Discard, with state and outputs untouched. The master may correct the input and step again.
getFMUstate/setFMUstate snapshot the complete state (plant, noise generator, clock) in memory;
serialization is not offered.
"""
from __future__ import annotations

import copy
import math

from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Status

from plant_models.noise import NoiseSource
from plant_models.ph_plant import PhPlant as PlantCore
from plant_models.ph_plant import PhPlantConfig, saturate

_DEFAULT = PhPlantConfig()
_INPUTS = {"u": "base flow q3 (manipulated variable), saturated to [u_min, u_max]",
           "q1": "acid flow (disturbance)", "q2": "buffer flow (disturbance)"}
_OUTPUTS = {"y": "measured pH: pH plus uniform noise in [-noise_amplitude, noise_amplitude]",
            "pH": "effluent pH without noise", "h": "tank level",
            "Wa4": "effluent reaction invariant Wa4 (charge)", "Wb4": "effluent reaction invariant Wb4 (carbonate)",
            "u_applied": "base flow that acted over the last step, after saturation (at start: saturated u0)"}
_PARAMETERS = {
    "u0": (Real, 15.55, "base flow whose exact steady state is the initial state (saturated like u)"),
    "noise_amplitude": (Real, 0.01, "bound of the uniform measurement noise on y (pH); 0 gives y = pH"),
    "noise_seed": (Integer, 0, "seed of the measurement noise (non-negative)"),
    "u_min": (Real, _DEFAULT.u_min, "lower actuator limit of the base flow"),
    "u_max": (Real, _DEFAULT.u_max, "upper actuator limit of the base flow"),
    "max_substep_s": (Real, _DEFAULT.max_substep_s, "largest RK4 sub-step inside one communication step"),
    "level_model": (String, _DEFAULT.level, "outflow law: power (Cv4 (h+z)^n), sqrt (Cv sqrt(h)) or constant level"),
}
_STATE = (*_INPUTS, *_OUTPUTS, *_PARAMETERS, "_plant", "_noise", "_phase", "_t", "_stop", "_fault")


class PhPlant(Fmi2Slave):
    author = "rnnmpc"
    description = "pH-neutralisation tank (Hall & Seborg benchmark): base flow u -> measured pH y"
    log_categories = {"logStatusError": "refused steps and invalid parameters (doStep returns fmi2Discard)",
                      "logStatusWarning": "ignored parameter changes, saturated u0",
                      "logEvents": "initialization"}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u, self.q1, self.q2 = 15.55, _DEFAULT.q1, _DEFAULT.q2
        for name, (_, start, _) in _PARAMETERS.items():
            setattr(self, name, start)
        for name in _OUTPUTS:
            setattr(self, name, math.nan)  # defined only after initialization
        self._plant = self._noise = self._stop = self._fault = None
        self._phase, self._t = "instantiated", 0.0
        for name, desc in _INPUTS.items():
            self.register_variable(Real(name, causality=Fmi2Causality.input,
                                        variability=Fmi2Variability.continuous, description=desc))
        for name, desc in _OUTPUTS.items():
            self.register_variable(Real(name, causality=Fmi2Causality.output, variability=Fmi2Variability.continuous,
                                        initial=Fmi2Initial.calculated, description=desc))
        for name, (kind, _, desc) in _PARAMETERS.items():
            self.register_variable(kind(name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                                        description=desc, getter=lambda n=name: getattr(self, n),
                                        setter=self._fixed_setter(name)))

    def _fixed_setter(self, name):
        def setter(value):
            if self._phase in ("instantiated", "initialization"):
                setattr(self, name, value)
            else:
                self._log(f"parameter {name} is fixed; setting it to {value!r} after initialization is ignored",
                          Fmi2Status.warning, "logStatusWarning")
        return setter

    def _log(self, msg, status=Fmi2Status.error, category="logStatusError"):
        self.log(msg.replace("%", "%%"), status, category)  # the message is a printf format

    def setup_experiment(self, start_time, stop_time, tolerance):
        self._t, self._stop = start_time, stop_time

    def enter_initialization_mode(self):
        self._phase = "initialization"

    def exit_initialization_mode(self):
        self._phase = "step"
        try:
            if not math.isfinite(self._t):
                raise ValueError(f"startTime {self._t!r} is not finite")
            cfg = PhPlantConfig(q1=self.q1, q2=self.q2, u_min=self.u_min, u_max=self.u_max,
                                level=self.level_model, max_substep_s=self.max_substep_s)
            plant, noise = PlantCore(cfg, u0=self.u0), NoiseSource(self.noise_amplitude, self.noise_seed)
        except Exception as exc:  # remembered: every doStep discards with this reason
            self._fault = f"invalid parameter or initial input: {exc}"
            self._log(self._fault)
            return
        u_start = saturate(self.u0, cfg)
        if u_start != self.u0:
            self._log(f"u0 = {self.u0!r} outside [{cfg.u_min!r}, {cfg.u_max!r}]: starting at the steady state "
                      f"of u0 = {u_start!r}", Fmi2Status.warning, "logStatusWarning")
        self._plant, self._noise = plant, noise
        self._publish(u_start)
        self._log(f"steady state of u0 = {u_start!r} ml/s: pH = {plant.ph!r}, h = {plant.h!r} cm",
                  Fmi2Status.ok, "logEvents")

    def _publish(self, u_applied):
        p = self._plant
        self.pH, self.h, self.Wa4, self.Wb4, self.u_applied = p.ph, p.h, p.Wa4, p.Wb4, u_applied
        self.y = p.ph + self._noise.sample()

    def _refusal(self, t, h):
        """Why doStep(t, h) must not run, or None."""
        if self._fault is not None:
            return self._fault
        if self._phase != "step":
            return f"doStep is not allowed in state '{self._phase}' (call exitInitializationMode first)"
        if not (isinstance(h, float) and math.isfinite(h) and h > 0):
            return f"communication step size {h!r} must be finite and > 0"
        tol = 1e-9 * max(1.0, abs(self._t), h)
        if not (math.isfinite(t) and abs(t - self._t) <= tol):
            return f"currentCommunicationPoint {t!r} does not match the expected time {self._t!r}"
        if self._stop is not None and t + h > self._stop + tol:
            return f"step to {t + h!r} would pass stopTime {self._stop!r}"
        for name in _INPUTS:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                return f"input {name} = {v!r}: a flow must be finite and >= 0"
        return None

    def do_step(self, current_time, step_size):
        try:
            reason = self._refusal(current_time, step_size)
            if reason is None:
                self._plant.step(self.u, step_size, q1=self.q1, q2=self.q2)  # commits only on success
                self._t = current_time + step_size
                self._publish(saturate(self.u, self._plant.cfg))
                return True
        except Exception as exc:  # never fmi2Fatal: the importer keeps running
            reason = f"{type(exc).__name__}: {exc}"
        self._log(f"doStep(t={current_time!r}, h={step_size!r}) refused, state unchanged: {reason}")
        return False

    def terminate(self):
        self._phase = "terminated"

    def _get_fmu_state(self):
        return {"snapshot": copy.deepcopy({k: getattr(self, k) for k in _STATE})}

    def _set_fmu_state(self, state):
        for k, v in copy.deepcopy(state["snapshot"]).items():
            setattr(self, k, v)
