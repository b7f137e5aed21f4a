"""rnnmpc: RNN model + identification, LMI design and certificates, runtime observer /
static law / tube NMPC, the controller FMU adapter and the ``rnnmpc`` command line."""

__version__ = "0.1.0"
