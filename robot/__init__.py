"""Robot: arm kinematics, CLIK, trajectories, hand control, simulation, trajectory export."""
