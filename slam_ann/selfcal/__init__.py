"""Self-calibration of the range corrector from a recorded run, without a wall.

SLAM's best map and path stand in for the wall and the tape measure: every usable beam is cast
into the map from its pose, and where the expected range is well defined the pair (reading,
expected range) becomes a calibration row. numpy only, apart from the filter's own de-skew
(``slam_ann.rbpf.scan.beam_offsets``), which is imported where it is used.

* ``raycast``: the first occupied cell along a ray through an occupancy grid (exact traversal);
* ``surface``: per-cell beam-endpoint moments, and the local wall line (point, normal) they give;
* ``pairs``: the beams of a SLAM result, their expected ranges, and every rejection by name;
* ``components``: a curve as offset + slope * (d - pivot) + residual wave, and what is recovered;
* ``figure``: the learned corrections against the wall-calibrated and the true curve.
"""
