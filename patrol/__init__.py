"""patrol: online mission planning for a patrol of fixed-wing mini-drones on the Paparazzi Ivy bus."""

__version__ = "0.1.0"
