"""Calibration datasets in simulation: the wall protocol of Jamaludin et al.

The laser (on its robot) faces a flat wall with beam 0 perpendicular to it. At each distance
``D`` (laser to wall) it records ``readings_per_distance`` revolutions; each yields one reading of
beam 0 (true distance ``D``) and, with ``beam_half_width_deg`` > 0, of every beam within that
angle of it (true distance along the beam ``D / cos(angle)``). Readings come from the sensor's
``RangeErrorModel``; dropouts and out-of-band readings stay in the table as 0.0, as a real
recording would hold them.
"""

from __future__ import annotations

from dataclasses import asdict

import numpy as np
import torch

from slam_ann.geometry import wrap_angle
from slam_ann.io.calibration import CalibrationTable
from slam_ann.sensor.lds01 import RangeErrorModel
from slam_ann.sensor.spec import SensorConfig
from slam_ann.sim.config import CalibrationConfig

# Independent random streams of one seed: the main table and the held-out one.
STREAMS = {"main": 0, "heldout": 1}
PROTOCOL = (
    "laser faces a flat wall, beam 0 perpendicular; readings_per_distance revolutions per "
    "distance; true_distance = laser-to-wall distance along the beam (D / cos(beam_angle)); "
    "0.0 = no valid reading (dropout or outside [range_min, range_max])"
)


def calibration_beams(sensor: SensorConfig, half_width_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """Beams used: indices ``(K,)`` and their angles ``(K,)`` (rad, wrapped to [-pi, pi)) within
    ``half_width_deg`` of beam 0 (beam 0 always)."""
    ang = wrap_angle(sensor.angles - sensor.angles[0])
    idx = np.nonzero(np.abs(ang) <= np.deg2rad(half_width_deg) + 1e-12)[0]
    if 0 not in idx:
        idx = np.concatenate([[0], idx])
    return idx, wrap_angle(sensor.angles[idx])


def simulate_calibration(
    sensor: SensorConfig,
    calib: CalibrationConfig,
    seed: int,
    which: str = "main",
) -> CalibrationTable:
    """The calibration table of ``sensor`` under ``calib``'s protocol.

    ``which="main"``: the distances ``calib.distances`` selects; ``"heldout"``: the held-out
    distances (an independent random stream of the same seed). Rows are ordered by distance, then
    revolution, then beam: ``M = D * readings_per_distance * K`` rows for ``D`` distances and
    ``K`` beams. Deterministic given ``seed``.
    """
    if which not in STREAMS:
        raise ValueError(f"which must be one of {list(STREAMS)}, got {which!r}")
    dist = calib.selected_distances() if which == "main" else calib.heldout_distances()
    beam_idx, beam_ang = calibration_beams(sensor, calib.beam_half_width_deg)
    beam_off = wrap_angle(beam_ang - wrap_angle(sensor.angles[0]))
    n = calib.readings_per_distance
    # (D, N, K): a wall at D seen along each used beam.
    true = np.broadcast_to(
        dist[:, None, None] / np.cos(beam_off)[None, None, :], (len(dist), n, len(beam_idx))
    )
    seq = np.random.SeedSequence([int(seed), STREAMS[which]])
    gen = torch.Generator().manual_seed(int(seq.generate_state(1, np.uint64)[0] >> np.uint64(1)))
    model = RangeErrorModel(sensor)
    readings = model.sample(
        torch.from_numpy(np.ascontiguousarray(true)), gen, torch.from_numpy(beam_ang)
    ).numpy()
    c = model.coefficients
    meta = {
        "protocol": PROTOCOL,
        "which": which,
        "seed": int(seed),
        "distances": [float(d) for d in dist],
        "readings_per_distance": int(n),
        "beams": [int(b) for b in beam_idx],
        "mount": list(sensor.mount),
        "sensor": asdict(sensor),
        "calibration": asdict(calib),
        # The unit's hidden bias curve (for analysis; a real unit would not tell).
        "bias_coefficients": {
            "offset": c.offset,
            "scale": c.scale,
            "amp": c.amp,
            "period": c.period,
            "phase": c.phase,
        },
    }
    return CalibrationTable(
        true_distance=true.reshape(-1).astype(np.float64),
        reading=readings.reshape(-1).astype(np.float64),
        beam_angle=np.broadcast_to(beam_ang, true.shape).reshape(-1).astype(np.float64),
        profile=sensor.name,
        unit=int(sensor.unit),
        meta=meta,
        source=f"sim:calibration:{sensor.name}:{which}",
    )
