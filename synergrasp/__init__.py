"""synergrasp: from RGB-D recordings of human grasps to synergy-based robot grasps.

Stages (each a subpackage): ``synergrasp.capture`` → ``synergrasp.estimation`` →
``synergrasp.database`` → ``synergrasp.synthesis`` → ``synergrasp.robot``; ``synergrasp.datasets``
generates synthetic sessions with known truth.
"""

__version__ = "0.1.0"
