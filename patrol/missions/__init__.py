"""Embedded missions (package data)."""
