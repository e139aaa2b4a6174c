"""Typed RBPF configuration: GMapping's parameters under their own names (snake_case, SI units).

Values live in ``configs/slam/*.yaml`` (``gmapping`` = the gfs defaults, ``gmapping_carmen`` = the
same for the classic CARMEN logs, ``turtlebot3`` = the Turtlebot3 package's LDS-01 tuning); this
dataclass holds their meaning and checks them. Where slam-ann departs from GMapping the field says
so (docs/slam.md lists every departure).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

from slam_ann.errors import ConfigError


class MatchTarget(Enum):
    """What a beam endpoint's distance is measured to (see ``slam_ann.rbpf.likelihood``)."""

    centres = "centres"
    mean_hits = "mean_hits"
    gmapping_mean = "gmapping_mean"


class CountMode(Enum):
    """How a scan's beams count into map cells (see ``slam_ann.grid.occupancy``)."""

    beam = "beam"  # GMapping: a visit per beam crossing, a visit and a hit per beam end
    scan = "scan"  # a cell changes at most once per scan


class UnseenEndpoints(Enum):
    """How a beam ending in never-observed map space counts (``slam_ann.rbpf.likelihood``)."""

    miss = "miss"  # GMapping: the climb scores it 0, the weight takes the null likelihood
    skip_match = "skip_match"  # left out of the hill climb; the weight as GMapping's
    skip = "skip"  # left out of that particle's match and weight at this scan


class OnOutside(Enum):
    """What to do when a scan reaches beyond the map."""

    grow = "grow"
    error = "error"


@dataclass(frozen=True)
class GMappingConfig:
    """One RBPF's parameters. Lengths in m, angles in rad, times in s.

    (No field may be annotated ``str``: the GMapping field named ``str`` shadows the builtin when
    annotations are resolved; choices are Enums, which also validate at compose time.)

    GMapping's names: ``particles``, ``delta`` (cell size), ``max_range`` (readings above are
    dropped), ``max_urange`` (usable range: longer readings only clear free space up to it),
    ``sigma`` (score kernel, m^2), ``kernel_size`` (cells), ``lstep``/``astep`` (first hill-climb
    steps), ``iterations`` (step halvings), ``lsigma`` (likelihood scale, m^2), ``ogain`` (weight
    smoothing), ``lskip`` (beams skipped), ``minimum_score`` (accept a match above it), motion
    noise ``srr``/``srt``/``str``/``stt``, gates ``linear_update``/``angular_update``/
    ``temporal_update`` (< 0: off), ``resample_threshold`` (Neff / N), map extent
    ``xmin..ymax`` (all four null: computed from the log). ``llsamplerange``, ``llsamplestep``,
    ``lasamplerange``, ``lasamplestep`` are accepted for tuning carried over from GMapping and, as
    in GMapping's scan-matching path, unused.

    Ours: ``fullness_threshold`` (GMapping's hard-coded 0.1: a cell is occupied for matching when
    hits/visits exceed it), ``occ_thresh`` (slam_gmapping's threshold for the published map),
    ``max_rounds`` (cap on batched hill-climb rounds), ``match_target`` (``centres``: score
    endpoints by the distance between cell centres; ``mean_hits``: to a mean hit point kept in the
    cell word, 1/32 cell, at most 15 hits, moved by integer steps; ``gmapping_mean``: to GMapping's
    own mean, an exact per-cell sum of hit points over an uncapped count, in an accumulator plane
    beside the tiles: 4x the map memory), ``count`` (``beam``: GMapping's per-beam visits and hits;
    ``scan``: each cell at most once per scan), ``unseen_endpoints`` (``miss``: as GMapping, a beam
    ending in never-observed space scores nothing in the climb and costs the null likelihood;
    ``skip_match``: it is left out of that particle's hill climb, the weight as GMapping's;
    ``skip``: left out of the climb and the weight), ``motion_prior`` (the hill climb maximises
    the score minus ``motion_prior`` times the squared Mahalanobis distance / 2 from the
    particle's motion sample, with the motion model's std for the motion since the last processed
    scan: a direction the scan cannot fix follows the motion model; 0 is GMapping's pure score),
    ``heading_search`` (rad, 0: off; before the climb each particle's heading is tried at the
    motion sample's ``+-j * heading_search_step`` up to ``+-heading_search``, at the sample's
    position, and the climb starts from the best-scoring heading if it beats the sample's: a
    coarse correlative search over yaw, in the manner of Olson's correlative scan matching, for
    turns whose odometry heading is off by more than the climb's basin; GMapping has none),
    ``deskew`` (undo a spinning
    head's motion skew from per-beam times), ``map_margin`` (m added around the computed extent: on
    CPU the maps are zeroed lazily, so a generous extent costs address space, not RAM),
    ``on_outside`` (``grow``/``error`` when data leave the map), ``chunk_samples`` (ray samples per
    map-update chunk, bounds temporary memory), ``tensor_threads`` (torch threads while the
    tensor kernels run on the CPU, 0: torch's own setting; 1 by default, see
    ``slam_ann.threads``), ``cuda_graphs`` (CUDA only: the scan match, each reading's motion step
    and, under ``count: scan``, the map update replay captured CUDA graphs instead of
    dispatching their operations, ``slam_ann.rbpf.graphs``; ``chunk_samples`` then does not
    apply to a captured map update).
    """

    particles: int = 30
    delta: float = 0.05
    max_range: float = 80.0
    max_urange: float = 80.0
    sigma: float = 0.05
    kernel_size: int = 1
    lstep: float = 0.05
    astep: float = 0.05
    iterations: int = 5
    lsigma: float = 0.075
    ogain: float = 3.0
    lskip: int = 0
    minimum_score: float = 0.0
    srr: float = 0.1
    srt: float = 0.1
    str: float = 0.1  # noqa: A003 - GMapping's name (translation noise from rotation)
    stt: float = 0.1
    linear_update: float = 1.0
    angular_update: float = 0.5
    temporal_update: float = -1.0
    resample_threshold: float = 0.5
    xmin: float | None = None
    ymin: float | None = None
    xmax: float | None = None
    ymax: float | None = None
    llsamplerange: float = 0.01
    llsamplestep: float = 0.01
    lasamplerange: float = 0.005
    lasamplestep: float = 0.005
    fullness_threshold: float = 0.1
    occ_thresh: float = 0.25
    max_rounds: int = 40
    match_target: MatchTarget = MatchTarget.centres
    count: CountMode = CountMode.scan
    unseen_endpoints: UnseenEndpoints = UnseenEndpoints.miss
    motion_prior: float = 0.0
    heading_search: float = 0.0
    heading_search_step: float = 0.02
    deskew: bool = True
    map_margin: float = 20.0
    on_outside: OnOutside = OnOutside.grow
    chunk_samples: int = 4_000_000
    tensor_threads: int = 1
    cuda_graphs: bool = False

    def __post_init__(self) -> None:
        def need(cond: bool, key: str, what: str) -> None:
            if not cond:
                raise ConfigError(f"slam.{key} must be {what}, got {getattr(self, key)!r}")

        need(self.particles >= 1, "particles", ">= 1")
        need(self.delta > 0, "delta", "> 0")
        need(self.max_range > 0, "max_range", "> 0")
        need(0 < self.max_urange, "max_urange", "> 0")
        need(self.sigma > 0, "sigma", "> 0")
        need(0 <= self.kernel_size <= 3, "kernel_size", "in 0..3 (the 4-bit match field)")
        need(self.lstep > 0, "lstep", "> 0")
        need(self.astep > 0, "astep", "> 0")
        need(self.iterations >= 0, "iterations", ">= 0")
        need(self.lsigma > 0, "lsigma", "> 0")
        need(self.ogain > 0, "ogain", "> 0")
        need(self.lskip >= 0, "lskip", ">= 0")
        for key in ("srr", "srt", "str", "stt"):
            need(getattr(self, key) >= 0, key, ">= 0")
        need(self.linear_update >= 0, "linear_update", ">= 0")
        need(self.angular_update >= 0, "angular_update", ">= 0")
        need(0 <= self.resample_threshold <= 1, "resample_threshold", "in [0, 1]")
        need(0 < self.fullness_threshold < 1, "fullness_threshold", "in (0, 1)")
        need(0 < self.occ_thresh < 1, "occ_thresh", "in (0, 1)")
        need(self.max_rounds >= self.iterations + 1, "max_rounds", ">= iterations + 1")
        need(self.map_margin >= 0, "map_margin", ">= 0")
        need(self.chunk_samples >= 1, "chunk_samples", ">= 1")
        need(self.tensor_threads >= 0, "tensor_threads", ">= 0")
        need(self.motion_prior >= 0, "motion_prior", ">= 0")
        need(0 <= self.heading_search <= math.pi, "heading_search", "in [0, pi] rad")
        need(self.heading_search_step > 0, "heading_search_step", "> 0")
        need(self.heading_search_steps <= 1000, "heading_search", "<= 1000 heading_search_step")
        extent = (self.xmin, self.ymin, self.xmax, self.ymax)
        if any(v is None for v in extent) and not all(v is None for v in extent):
            raise ConfigError(
                f"slam.xmin/ymin/xmax/ymax must be all set or all null, got {list(extent)}"
            )
        if self.xmin is not None and not (self.xmin < self.xmax and self.ymin < self.ymax):
            raise ConfigError(
                f"slam map extent must have xmin < xmax and ymin < ymax, got {extent}"
            )

    @property
    def heading_search_steps(self) -> int:
        """Candidate headings on each side of the motion sample (0: no heading search)."""
        return int(round(self.heading_search / self.heading_search_step))

    @property
    def fixed_extent(self) -> tuple[float, float, float, float] | None:
        """``(xmin, ymin, xmax, ymax)`` when the config fixes the map extent, else None."""
        if self.xmin is None:
            return None
        return (self.xmin, self.ymin, self.xmax, self.ymax)
