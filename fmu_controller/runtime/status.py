"""Status strings of the runtime controllers and their integer codes (the FMU's
``solver_status`` output). Codes are stable (tests and traces rely on them); codes 1 and 2
belonged to solver paths the runtime no longer has and are not produced.

=================  ====  ==================================================================
status             code  meaning
=================  ====  ==================================================================
optimal               0  a solve converged; its plan passed the check of opt:NMPC (applied)
fallback              3  no certified plan: the shifted previous plan (counted as failure)
infeasible            4  no plan at all: static law clipped to U (outside the region)
static                5  static-law mode (eq:control_law_tracking)
no_setpoint           6  no admissible setpoint accepted yet
suboptimal            7  a solve stopped by its iteration budget; its plan passed the check
                         and costs no more than the candidate (applied, certified)
candidate             8  no solve result accepted: the certified shifted candidate applied
=================  ====  ==================================================================

Flags (any combination, reported next to the status): ``measurement_invalid``,
``setpoint_inadmissible``, ``static_uncertified``, ``input_clipped``, ``outside_region``.

Target status (next to the tracked target ``y_target``): ``request`` (the requested
setpoint is tracked), ``governed`` (an intermediate admissible target on the way to the
request: the request's FHOCP is not feasible yet from the current state), ``none``.
"""
OPTIMAL = "optimal"
FALLBACK = "fallback"
INFEASIBLE = "infeasible"
STATIC = "static"
NO_SETPOINT = "no_setpoint"
SUBOPTIMAL = "suboptimal"
CANDIDATE = "candidate"

CODES = {OPTIMAL: 0, FALLBACK: 3, INFEASIBLE: 4, STATIC: 5, NO_SETPOINT: 6, SUBOPTIMAL: 7, CANDIDATE: 8}

#: statuses whose plan passed the check of opt:NMPC at this step (the guarantees hold)
CERTIFIED_STATUSES = (OPTIMAL, SUBOPTIMAL, CANDIDATE)

FLAG_MEASUREMENT_INVALID = "measurement_invalid"
FLAG_SETPOINT_INADMISSIBLE = "setpoint_inadmissible"
FLAG_STATIC_UNCERTIFIED = "static_uncertified"
FLAG_INPUT_CLIPPED = "input_clipped"
FLAG_OUTSIDE_REGION = "outside_region"

TARGET_REQUEST = "request"
TARGET_GOVERNED = "governed"
TARGET_NONE = "none"
