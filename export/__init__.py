"""ONNX export (installed as slam_ann_export), with parity against the torch model."""

# First, before anything here imports torch: slam_ann sets OMP_WAIT_POLICY, which libgomp reads
# only when torch loads it (see slam_ann/__init__.py).
import slam_ann  # noqa: F401
