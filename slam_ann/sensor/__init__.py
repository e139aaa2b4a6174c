"""Laser sensor: specification, the LDS-01 error model, the range-corrector network."""
