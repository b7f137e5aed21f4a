"""Analyses on a finished design (issue 5): region of attraction (the paper's Fig. 2) and the
cvxpy-free design loader they share with the CLI.

Modules:
- design_data  load a design artefact's ``controller_data`` for the runtime WITHOUT importing
               fmu_controller.design (which may pull in cvxpy); default design path
- roa          grid of (initial steady state y_bar0, setpoint y_bar): static-law certificate
               test and FHOCP feasibility at k = 0 for N = 3 / 10, over local processes or Dask
- roa_plot     the PNG of Fig. 2 (overlaid regions, axes y_bar vs y_bar0)
"""
