"""Capture: reading and writing RGB-D sessions (MCAP), frames, the camera model, blue-marker detection."""
