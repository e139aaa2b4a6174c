"""The library's layering: slam_ann imports no Lightning, onnxruntime, slam_ann_training or
slam_ann_export (the installed names of training/ and export/)."""

import subprocess
import sys

CODE = """
import importlib, pkgutil, sys
BLOCK = ('lightning', 'pytorch_lightning', 'onnxruntime', 'slam_ann_training', 'slam_ann_export')
class Block:
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in BLOCK:
            raise ImportError('blocked ' + name)
sys.meta_path.insert(0, Block())
import slam_ann
names = [m.name for m in pkgutil.walk_packages(slam_ann.__path__, 'slam_ann.')]
for name in names:
    importlib.import_module(name)
print(len(names), sorted(set(BLOCK) & {k.split('.')[0] for k in sys.modules}))
"""


def test_every_library_module_imports_with_lightning_onnxruntime_training_export_blocked():
    out = subprocess.run([sys.executable, "-c", CODE], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-3000:]
    count, leaked = out.stdout.split(" ", 1)
    assert int(count) > 40
    assert leaked.strip() == "[]"
