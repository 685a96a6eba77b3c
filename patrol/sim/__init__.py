"""A fixed-wing patrol simulator standing in for Paparazzi's server, link and aircraft.

:class:`~patrol.sim.simulator.Simulator` is the core (no I/O); ``patrol sim`` runs it on an Ivy bus.
"""
