"""Status strings of the runtime controllers and their integer codes (the FMU's
``solver_status`` output). Lower is better; codes are stable (tests and traces rely on them).

=================  ====  ==================================================================
status             code  meaning
=================  ====  ==================================================================
optimal               0  first solver's plan accepted (FATROP by default)
optimal_second        1  second solver's plan accepted (IPOPT by default)
setpoint_pending      2  new setpoint's FHOCP infeasible; plan for the previous setpoint
fallback              3  no solver accepted: shifted plan + eq:control_law_aux (counted)
infeasible            4  no feasible plan ever / any more: static law clipped to U
static                5  static-law mode (eq:control_law_tracking)
no_setpoint           6  no admissible setpoint accepted yet
=================  ====  ==================================================================

Flags (any combination, reported next to the status): ``measurement_invalid``,
``setpoint_inadmissible``, ``static_uncertified``, ``input_clipped``, ``outside_region``.
"""
OPTIMAL = "optimal"
OPTIMAL_SECOND = "optimal_second"
SETPOINT_PENDING = "setpoint_pending"
FALLBACK = "fallback"
INFEASIBLE = "infeasible"
STATIC = "static"
NO_SETPOINT = "no_setpoint"

CODES = {OPTIMAL: 0, OPTIMAL_SECOND: 1, SETPOINT_PENDING: 2, FALLBACK: 3, INFEASIBLE: 4, STATIC: 5,
         NO_SETPOINT: 6}

FLAG_MEASUREMENT_INVALID = "measurement_invalid"
FLAG_SETPOINT_INADMISSIBLE = "setpoint_inadmissible"
FLAG_STATIC_UNCERTIFIED = "static_uncertified"
FLAG_INPUT_CLIPPED = "input_clipped"
FLAG_OUTSIDE_REGION = "outside_region"

# how the tracked target relates to the request (StepResult.target_status)
TARGET_REQUEST = "request"      # the requested setpoint itself is tracked
TARGET_GOVERNED = "governed"    # an intermediate admissible target on the way to the request
TARGET_NONE = "none"            # no admissible setpoint yet
