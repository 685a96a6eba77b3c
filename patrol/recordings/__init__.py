"""Recordings of an Ivy bus (``patrol record``), played back (``patrol replay``) or checked against fresh agents."""
