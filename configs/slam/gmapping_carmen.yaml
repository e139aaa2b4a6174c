# The gfs defaults for the classic CARMEN logs (MIT CSAIL, Intel): 30 particles, maxUrange 80,
# maxrange 80, sigma 0.05, kernelSize 1, lstep/astep 0.05, iterations 5, lsigma 0.075, ogain 3,
# lskip 0, minimumScore 0, srr = srt = str = stt = 0.1, linearUpdate 1.0, angularUpdate 0.5,
# resampleThreshold 0.5 -- the parameters of the C++ GMapping anchor runs (docs/benchmarks.md).
defaults:
  - gmapping
  - _self_
max_range: 80.0
max_urange: 80.0
# A fast turn whose odometry heading lags the scan (MIT CSAIL read without its -0.127 s lag) can
# start every particle's climb outside the right basin: headings +-0.4 rad (23 degrees, about the
# 0.5 rad angular_update's turn between scans) are scored first (GMappingConfig.heading_search;
# over 20 seeds of MIT CSAIL like for like: 4 divergences -> 0, docs/accuracy.md).
heading_search: 0.4
