# GMapping's own defaults (OpenSLAM gmapping, gfs / gridslamprocessor; ../shared/GMAPPING.md),
# under GMapping's names in snake_case. particles 30 as in the paper (Jamaludin et al. 2023).
particles: 30
delta: 0.05            # m per cell
max_range: 80.0        # m, readings above are dropped ("maxRange")
max_urange: 80.0       # m, usable range: longer readings only clear free space ("maxUrange")
sigma: 0.05            # m^2, score kernel
kernel_size: 1         # cells, window half-size of the endpoint search
lstep: 0.05            # m, first hill-climb step
astep: 0.05            # rad, first hill-climb step
iterations: 5          # step halvings of the hill climb
lsigma: 0.075          # m^2, likelihood scale
ogain: 3.0             # weight smoothing gain
lskip: 0               # beams skipped between used beams
minimum_score: 0.0     # accept a match only above this score
srr: 0.1               # odometry error: translation from translation
srt: 0.1               # odometry error: rotation from translation (ROS slam_gmapping: 0.2)
str: 0.1               # odometry error: translation from rotation
stt: 0.1               # odometry error: rotation from rotation (ROS slam_gmapping: 0.2)
# A scan is processed once the motion since the last one *exceeds* a threshold (OpenSLAM's
# gridslamprocessor.cpp compares with '>'; ROS slam_gmapping's copy does too for the motion and adds
# the temporal gate): with both at 0, every scan with any motion is processed, stationary ones not.
linear_update: 1.0     # m travelled before a scan is processed
angular_update: 0.5    # rad turned before a scan is processed
temporal_update: -1.0  # s between processed scans regardless of motion; < 0: off
resample_threshold: 0.5  # resample when Neff < this * particles
xmin: null             # map extent (m); all null: computed from the log (offline)
ymin: null
xmax: null
ymax: null
llsamplerange: 0.01    # GMapping's likelihood-sampling ranges: accepted, unused on its
llsamplestep: 0.01     # scan-matching path (and on ours)
lasamplerange: 0.005
lasamplestep: 0.005
# Ours (see slam_ann/rbpf/config.py):
fullness_threshold: 0.1   # GMapping's hard-coded occupied test for matching (hits/visits > 0.1)
occ_thresh: 0.25          # slam_gmapping's occ_thresh for the published (saved) map
max_rounds: 40            # cap on hill-climb rounds (GMapping: none)
match_target: centres     # centres | mean_hits | gmapping_mean: what an endpoint's distance is to
                          # (cell centres; a 1/32-cell mean in the cell word, capped at 15 hits;
                          # GMapping's exact mean, sum of hits / uncapped count: 4x map memory)
count: scan               # beam (GMapping: a visit per beam crossing, a hit per beam end) | scan (each cell once per scan)
unseen_endpoints: miss    # miss (GMapping: a beam ending in never-observed space is a miss) | skip_match | skip
motion_prior: 0.0         # weight of the motion model in the hill climb's objective (0: GMapping's pure score)
heading_search: 0.0       # rad: headings tried before the climb, +-this around the motion sample (0: off, as GMapping)
heading_search_step: 0.02 # rad between those headings
deskew: true              # undo a spinning head's motion skew from per-beam times
map_margin: 20.0          # m around the computed extent (lazily allocated on CPU)
on_outside: grow          # grow | error when a scan leaves the map
chunk_samples: 4000000    # ray samples per map-update chunk (torch backend temporaries)
tensor_threads: 1         # torch threads for the tensor kernels on the CPU (0: torch's setting)
cuda_graphs: false        # CUDA only: scan match, motion and (count: scan) map update replay captured CUDA graphs
