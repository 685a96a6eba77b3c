"""Paparazzi server logs (.log definitions, .data telemetry) read leniently, and the ground messages they imply."""
