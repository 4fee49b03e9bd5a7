"""Datasets: the grasp-type catalogue, the synthetic session generator, package data."""
