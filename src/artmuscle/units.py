"""Unit conversions at the edges (configs, CLI, plots, I/O): SI inside, these factors outside."""

from __future__ import annotations

import math

#: Pascal per bar.
PA_PER_BAR = 1.0e5
#: Radians per degree.
RAD_PER_DEG = math.pi / 180.0
#: m^3 per cm^3.
M3_PER_CM3 = 1.0e-6
