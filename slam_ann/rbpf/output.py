"""The files a SLAM run leaves: per trial a map_server map, its path, its scan log and a preview.

One writer for both layouts the apps use: ``slam-ann-slam`` puts trial 0 in the run folder and,
for K > 1, every trial in ``trial_<k>/`` (``SlamResult.save``); ``slam-ann-evaluate`` puts every
trial, K = 1 included, in ``<condition>/trial_<k>/`` (``every_trial_in_folder=True``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from slam_ann.io.atomic import write_text_atomic
from slam_ann.jsonio import dumps


@dataclass(frozen=True)
class SavedRun:
    """What ``save_trials`` wrote: ``maps`` the map YAML of each trial ``(K,)`` (for the
    layout with trial 0 in the run folder, trial 0's is the run folder's) and ``written`` every
    path, in writing order."""

    maps: list[Path]
    written: list[Path]


def save_trials(
    result, out_dir: str | Path, preview: bool = True, every_trial_in_folder: bool = False
) -> SavedRun:
    """Write a ``SlamResult``'s trials into ``out_dir``: per trial ``map.pgm`` + ``map.yaml``
    (map_server trinary), ``trajectory.tum``, ``scans.csv`` and, with ``preview``, ``map.png``;
    then ``slam.json`` (``result.summary()``). Layout: trial 0 in ``out_dir`` and, when K > 1,
    each trial k in ``out_dir/trial_<k>/``; with ``every_trial_in_folder`` only the latter, for
    every K. Each file is written atomically."""
    from slam_ann.io.map_server import save_map_png, write_map
    from slam_ann.io.tum import write_tum

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    targets = [] if every_trial_in_folder else [(0, out)]
    if every_trial_in_folder or result.trials > 1:
        targets += [(k, out / f"trial_{k}") for k in range(result.trials)]
    maps: dict[int, Path] = {}
    written: list[Path] = []
    for k, folder in targets:
        folder.mkdir(parents=True, exist_ok=True)
        trinary = result.trinary_map(k)
        yaml_path = write_map(trinary, folder / "map.yaml", mode="trinary")
        maps.setdefault(k, yaml_path)
        written.append(yaml_path)
        written.append(write_tum(folder / "trajectory.tum", result.trajectories[k]))
        written.append(write_text_atomic(folder / "scans.csv", result.scan_log_csv(k)))
        if preview:
            written.append(save_map_png(trinary, folder / "map.png", result.trajectories[k]))
    written.append(write_text_atomic(out / "slam.json", dumps(result.summary())))
    return SavedRun([maps[k] for k in range(result.trials)], written)
