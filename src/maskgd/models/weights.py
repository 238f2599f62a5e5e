"""Pretrained weights from torchvision's cache or a local file, never required."""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn
from torchvision.models import WeightsEnum


class WeightsError(RuntimeError):
    """Weights that were asked for and cannot be had; the message says where they were looked for."""


def names_weights(spec: str | None) -> bool:
    """Whether ``spec`` asks for pretrained weights (``imagenet`` or a path) rather than ``none``."""
    return spec not in (None, "", "none")


def load_weights(spec: str | None, imagenet: WeightsEnum) -> dict[str, torch.Tensor] | None:
    """A state dict for ``spec``: ``none`` (None), ``imagenet`` (torchvision's weights, from its
    cache under ``$TORCH_HOME/hub/checkpoints`` or downloaded where there is a network), or a path
    to a file saved with ``torch.save(state_dict)``."""
    if not names_weights(spec):
        return None
    if spec == "imagenet":
        cached = Path(torch.hub.get_dir()) / "checkpoints" / Path(imagenet.url).name
        try:
            return imagenet.get_state_dict(progress=False, check_hash=False)
        except Exception as error:  # offline, a proxy, a partial file: all mean the same to the user
            raise WeightsError(
                f"ImageNet weights {imagenet} are not in torchvision's cache ({cached}) and could not be "
                f"downloaded ({error}); copy the file there, or give its path instead of 'imagenet'"
            ) from error
    path = Path(spec).expanduser()
    if not path.is_file():
        raise WeightsError(f"{path}: no such weights file")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:
        raise WeightsError(f"{path}: not a readable state dict ({error})") from error


# Which setting usually explains a tensor that does not fit, by where it sits in the network.
_HINTS = {
    "box_predictor.cls_score": "another angle_bins",
    "box_predictor.bbox_pred": "another angle_bins",
    "encoder.features.0.weight": "other inputs (rgb / rgbh / rgbht)",
}


def apply_weights(module: nn.Module, state: dict[str, torch.Tensor], source: str, name: str = "weights") -> None:
    """Load ``state`` into ``module`` strictly. Weights of another architecture are refused with an
    error naming their ``source`` and the tensors that differ (shapes, missing, extra), the weights
    called ``name`` there (``parent`` for a fine-tuning's)."""
    own = module.state_dict()
    differ = [
        f"{key}: {name} {list(state[key].shape)}, this network {list(tensor.shape)}"
        + next((f" ({hint}?)" for part, hint in _HINTS.items() if part in key), "")
        for key, tensor in own.items()
        if key in state and state[key].shape != tensor.shape
    ]
    missing = sorted(own.keys() - state.keys())
    unexpected = sorted(state.keys() - own.keys())
    if differ or missing or unexpected:
        problems = differ[:3]
        if len(differ) > 3:
            problems.append(f"{len(differ) - 3} more tensors of other shapes")
        if missing:
            problems.append(f"missing from the {name}: {_first(missing)}")
        if unexpected:
            problems.append(f"not in this network: {_first(unexpected)}")
        raise WeightsError(f"{source}: weights do not fit this network; " + "; ".join(problems))
    module.load_state_dict(state, strict=True)


def _first(keys: list[str], shown: int = 3) -> str:
    return ", ".join(keys[:shown]) + (f" and {len(keys) - shown} more" if len(keys) > shown else "")
