# The gfs defaults for the classic CARMEN logs (MIT CSAIL, Intel): 30 particles, maxUrange 80,
# maxrange 80, sigma 0.05, kernelSize 1, lstep/astep 0.05, iterations 5, lsigma 0.075, ogain 3,
# lskip 0, minimumScore 0, srr = srt = str = stt = 0.1, linearUpdate 1.0, angularUpdate 0.5,
# resampleThreshold 0.5 -- the parameters of the C++ GMapping anchor runs (docs/benchmarks.md).
defaults:
  - gmapping
  - _self_
max_range: 80.0
max_urange: 80.0
