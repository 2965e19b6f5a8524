"""Unit conversion constants shared by the modules that read or show degrees."""

from __future__ import annotations

import math

#: One degree in radians: multiply a value in degrees (deg, deg/s, deg/s^2) by it for SI, divide to show degrees.
DEG = math.pi / 180.0
