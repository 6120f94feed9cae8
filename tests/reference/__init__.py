"""Slow, obviously correct twins of the fast paths in src/ (one module per stage)."""
