"""Rerun recordings (``--rrd FILE``), by what they show: one home for the project's rerun code.

- :mod:`~synergrasp.viz.recording`: opening, closing and reading back a recording; depth images;
- :mod:`~synergrasp.viz.session`: a session's camera, its detections (``detect``) and the tracked hand (``track``);
- :mod:`~synergrasp.viz.plan`: a grasp plan (``synthesize``);
- :mod:`~synergrasp.viz.execution`: an execution on the robot (``execute``).
"""

from synergrasp.viz.recording import depth_image, entity_paths, recording

__all__ = ["depth_image", "entity_paths", "recording"]
