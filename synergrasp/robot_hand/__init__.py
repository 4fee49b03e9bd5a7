"""The DLR/HIT Hand II as the stages share it: a hardware fact, not a stage.

- model.py: joints, forward kinematics, contact points, capsules and palm box (:func:`hand_model`);
- self_collision.py: finger vs finger and finger vs palm clearances (numpy, over postures);
- free_region.py: where in a synergy set's amplitude plane the hand is free of itself;
- _kernels.py: their compiled twins for one posture (numba).

The database's retargeting and synthesis use them alike; like every shared module in ``synergrasp/``
they import no stage (tests/pipeline/test_stage_imports.py).
"""
