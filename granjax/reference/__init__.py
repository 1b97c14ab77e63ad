"""Slow, obviously correct numpy engines used by the tests."""
