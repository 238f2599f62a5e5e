"""The networks: plain ``nn.Module``s, trained by the LightningModules in :mod:`maskgd.training`, and
:func:`to_tensor`, an image as they take it."""

from __future__ import annotations

import numpy as np
import torch


def to_tensor(image: np.ndarray) -> torch.Tensor:
    """An ``(H, W, 3)`` uint8 image as the ``(3, H, W)`` 0-1 float tensor the models take."""
    return torch.from_numpy(np.ascontiguousarray(image)).permute(2, 0, 1).float() / 255.0
