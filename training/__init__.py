"""Training apps (installed as slam_ann_training): fits, sweeps, the pipeline, selfcal."""

# First, before anything here imports torch: slam_ann sets OMP_WAIT_POLICY, which libgomp reads
# only when torch loads it (see slam_ann/__init__.py).
import slam_ann  # noqa: F401
