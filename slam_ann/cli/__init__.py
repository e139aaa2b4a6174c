"""Hydra command-line apps (``slam-ann-<verb>``); the only place in the library Hydra appears."""
