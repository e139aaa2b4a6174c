"""``CalibrationDataModule``: a ``PreparedData`` (``training.data``) as Lightning loaders.

Every split goes to Lightning as one full batch (LM: one trainlm epoch per step) or as shuffled
mini-batches (Adam), without per-row collation.
"""

from __future__ import annotations

import lightning as L
import torch
from torch.utils.data import DataLoader, Dataset, IterableDataset

from slam_ann_training.data import PreparedData, prepare_data

__all__ = ["CalibrationDataModule", "prepare_data"]


class _WholeSplit(Dataset):
    """One item: the whole split as ``(x (M, F), d (M,))`` (no per-row collation)."""

    def __init__(self, x: torch.Tensor, d: torch.Tensor):
        self.x, self.d = x, d

    def __len__(self) -> int:
        return 1

    def __getitem__(self, i: int) -> tuple[torch.Tensor, torch.Tensor]:
        return self.x, self.d


class _Minibatches(IterableDataset):
    """Shuffled mini-batches of a split, reshuffled every epoch from a seeded generator."""

    def __init__(self, x: torch.Tensor, d: torch.Tensor, batch_size: int, seed: int):
        self.x, self.d, self.batch_size = x, d, batch_size
        self.generator = torch.Generator().manual_seed(int(seed))

    def __iter__(self):
        perm = torch.randperm(self.d.shape[0], generator=self.generator)
        for i in range(0, perm.numel(), self.batch_size):
            idx = perm[i : i + self.batch_size]
            yield self.x[idx], self.d[idx]


class CalibrationDataModule(L.LightningDataModule):
    """Lightning view of a ``PreparedData``: full-batch or mini-batch train, val + test eval.

    ``batch_size=None`` hands the whole train split as one batch (LM); an int gives shuffled
    mini-batches (Adam) seeded by ``seed``. ``val_dataloader`` gives ``[val, test]`` and
    ``test_dataloader`` ``[test, heldout]`` (those present), each one full batch, for
    ``Trainer.validate`` / ``Trainer.test`` (``fit`` scores val and test itself, every epoch).
    """

    def __init__(self, data: PreparedData, batch_size: int | None = None, seed: int = 0):
        super().__init__()
        self.data = data
        self.batch_size = batch_size
        self.seed = seed
        self._t = {name: getattr(data, name).tensors() for name in ("train", "val", "test")}

    def train_dataloader(self) -> DataLoader:
        x, d = self._t["train"]
        if self.batch_size is None or self.batch_size >= d.shape[0]:
            return DataLoader(_WholeSplit(x, d), batch_size=None)
        return DataLoader(_Minibatches(x, d, self.batch_size, self.seed), batch_size=None)

    @property
    def eval_names(self) -> list[str]:
        """Names of ``val_dataloader``'s loaders, in order."""
        return (["val"] if len(self.data.val) else []) + ["test"]

    @property
    def test_names(self) -> list[str]:
        """Names of ``test_dataloader``'s loaders, in order."""
        return ["test"] + (["heldout"] if self.data.heldout is not None else [])

    def val_dataloader(self) -> list[DataLoader]:
        return [self._whole(name) for name in self.eval_names]

    def test_dataloader(self) -> list[DataLoader]:
        return [self._whole(name) for name in self.test_names]

    def _whole(self, name: str) -> DataLoader:
        t = self._t[name] if name in self._t else getattr(self.data, name).tensors()
        return DataLoader(_WholeSplit(*t), batch_size=None)
