"""The RBPF an app's configuration asks for, built and announced in one log line."""

from __future__ import annotations

import logging

log = logging.getLogger("slam_ann.slam")


def build_rbpf(cfg, scan_log, name: str, grid=None):
    """The ``slam_ann.rbpf.filter.RBPF`` for ``scan_log`` (``(T, B)`` scans) that ``cfg`` asks
    for: any config with ``slam`` (a ``GMappingConfig``), ``trials`` (K), ``seed``, ``device``
    (auto|cpu|cuda[:i]) and ``backend``; ``grid``: its starting ``GridSpec`` (None: the filter
    computes it from the log). Logs what will run where, under ``name``."""
    from slam_ann.rbpf.filter import RBPF

    rbpf = RBPF(
        cfg.slam,
        scan_log.laser,
        scan_log.angles,
        trials=cfg.trials,
        seed=cfg.seed,
        device=cfg.device,
        backend=cfg.backend,
        grid=grid,
    )
    log.info(
        "%s: %d scans of %d beams; %d trial(s) x %d particles on %s (%s kernels)",
        name,
        scan_log.num_scans,
        scan_log.num_beams,
        cfg.trials,
        cfg.slam.particles,
        rbpf.device,
        rbpf.backend,
    )
    return rbpf
