"""The 8 variables the annealing searches (the paper's eq. 2): two eigengrasp amplitudes and the
wrist's pose in the world, in this order, as one vector ``x`` (8,).

Index the vector by these names, not by offset: ``x[AMPLITUDES]`` (2,) rad, ``x[WRIST_XYZ]`` (3,) m,
``x[WRIST_RPY]`` (3,) rad roll-pitch-yaw. The compiled kernels (``_kernels`` modules) take the same
layout.
"""

from __future__ import annotations

AMPLITUDES = slice(0, 2)
WRIST_XYZ = slice(2, 5)
WRIST_RPY = slice(5, 8)
#: The wrist's six variables (x, y, z, roll, pitch, yaw), fixed in the fixed-wrist mode.
WRIST = slice(2, 8)
N_VARIABLES = 8
VARIABLE_NAMES = ("a1", "a2", "x", "y", "z", "roll", "pitch", "yaw")
