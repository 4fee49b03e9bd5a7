"""Synthesis: robot-hand model, objects and their catalogue, quality, collisions, annealing, closing."""
