"""Identification: fit the arm model to logged motion and predict what it has not seen.

- :mod:`~artmuscle.io.logs`: CSV logs (native or mapped), units, windows, resampling.
- :mod:`~artmuscle.identify.params`: free parameters by name, bounds and scaling.
- :mod:`~artmuscle.identify.model`: the free parameters in the arm model, the logs as arrays,
  the batched simulation.
- :mod:`~artmuscle.identify.fit`: simulation-error fit (Levenberg-Marquardt, several starts,
  files batched), fit percent, RMS error, identifiability; :func:`predict` simulates a robot
  as it is on logs (``artmuscle predict``).
- :mod:`~artmuscle.identify.report`: overlay plots (thesis Fig 5.3), the fitted robot as TOML,
  the JSON summary with the hysteresis caveat.
"""

from artmuscle.identify.fit import (
    Identification,
    evaluate,
    fit_percent,
    identify,
    predict,
    rms_error,
)
from artmuscle.identify.params import ParamSpec, free_parameters
from artmuscle.io.logs import MotionLog, parse_log_argument, read_log, write_native_log

__all__ = [
    "Identification",
    "MotionLog",
    "ParamSpec",
    "evaluate",
    "fit_percent",
    "free_parameters",
    "identify",
    "parse_log_argument",
    "predict",
    "read_log",
    "rms_error",
    "write_native_log",
]
