"""Paparazzi flight plans shipped with patrol (package data): ``patrol.xml``, the patrol's own."""
