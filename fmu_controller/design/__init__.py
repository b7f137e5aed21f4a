"""LMI design of observer, gain, tubes and terminal ingredients with certificates (issue 4).

Only this package imports cvxpy, and only in the SDP modules (observer, controller, terminal,
sdp); the numpy modules (sector, model, certificates, support, sampling) can be imported by
the runtime without pulling in cvxpy, because this ``__init__`` imports nothing eagerly.
"""
