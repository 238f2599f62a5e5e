"""U-Net++ over a VGG encoder: encoder, nested decoder and head, as in segmentation_models_pytorch.

The encoder is torchvision's VGG feature extractor (``vgg16``, or the lighter ``vgg11``) cut into
its five convolution blocks: four down-samplings, the paper's. ``width`` scales every block's
channels for a CPU-sized model; only ``width=1`` can take ImageNet weights. The decoder is the
nested dense skip pathway of U-Net++: node ``X[i][j]`` sees every earlier node of its level and the
up-sampled node below. With deep supervision every top node ``X[0][1..4]`` has a head and training
averages their losses; prediction uses the last.

``inputs``: ``rgb``, or ``rgbh`` with a fourth channel, the height above the table surface that a depth
camera gives (:func:`maskgd.segment.height_channel`): the object stands on the table whatever the
table looks like, which is what lets a small model find it on tables it never saw. ``rgbht`` adds a
fifth, how far each pixel's colour is from the table's colours in the view's outer band
(:func:`maskgd.segment.table_channel`): what the height misses of a thin or a dark object, whose depth
the sensor loses, still differs from the table in colour.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
import torch.nn.functional as F
from torch import nn
from torchvision.models import VGG11_Weights, VGG16_Weights
from torchvision.models.vgg import cfgs, make_layers

from maskgd.models.weights import apply_weights, load_weights

ENCODERS = {"vgg11": ("A", VGG11_Weights.IMAGENET1K_V1), "vgg16": ("D", VGG16_Weights.IMAGENET1K_V1)}
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
LEVELS = 5  # encoder blocks: four down-samplings
INPUTS = {"rgb": 3, "rgbh": 4, "rgbht": 5}  # input kind: channels
HEIGHT_INPUTS = ("rgbh", "rgbht")  # the kinds that read the height channel
TABLE_INPUTS = ("rgbht",)  # the kinds that read the table channel too


@dataclass(frozen=True)
class SegmenterConfig:
    encoder: str = "vgg16"
    width: float = 1.0
    decoder_channels: tuple[int, ...] = field(default=(32, 64, 128, 256))
    deep_supervision: bool = False
    pretrained: str = "none"
    input_size: int | None = None
    """Run at this size (longer side) and up-sample the logits back: a CPU-sized model's trade."""
    inputs: str = "rgb"
    height_dropout: float = 0.0
    """``rgbh``: the share of training views that read a blank height channel (zeros), drawn anew each
    epoch; above 0 the segmenter has learnt to read a view without depth as well (a colour camera)."""

    def __post_init__(self) -> None:
        if self.inputs not in INPUTS:
            raise ValueError(f"inputs must be one of {sorted(INPUTS)}, got {self.inputs!r}")
        if not 0.0 <= self.height_dropout <= 1.0 or (self.height_dropout and self.inputs not in HEIGHT_INPUTS):
            raise ValueError(
                f"height_dropout is a share (0-1) of a height-reading segmenter's training views "
                f"(inputs {' or '.join(HEIGHT_INPUTS)}), got {self.height_dropout} with inputs {self.inputs!r}"
            )
        if self.encoder not in ENCODERS:
            raise ValueError(f"encoder must be one of {sorted(ENCODERS)}, got {self.encoder!r}")
        if len(self.decoder_channels) != LEVELS - 1:
            raise ValueError(f"decoder_channels needs {LEVELS - 1} entries, one per level above the bottom")
        if self.pretrained not in ("none", "") and self.width != 1.0:
            raise ValueError("pretrained VGG weights need width 1.0")


class VGGEncoder(nn.Module):
    """torchvision's VGG ``features`` split at its max-pools into five blocks (stride 1 .. 16)."""

    def __init__(self, name: str, width: float = 1.0, in_channels: int = 3) -> None:
        super().__init__()
        cfg = [c if c == "M" else max(8, int(round(c * width))) for c in cfgs[ENCODERS[name][0]]]
        self.features = make_layers(cfg, batch_norm=False)
        if in_channels != 3:  # torchvision's VGG reads RGB: its first convolution, widened
            self.features[0] = nn.Conv2d(in_channels, cfg[0], kernel_size=3, padding=1)
        pools = [i for i, layer in enumerate(self.features) if isinstance(layer, nn.MaxPool2d)]
        # Block k starts after pool k-1 (the pool belongs to the block it feeds); the last pool is unused.
        self.bounds = list(zip([0, *pools[:-1]], pools, strict=True))
        self.channels = [c for i, c in enumerate(cfg) if c != "M" and (i + 1 == len(cfg) or cfg[i + 1] == "M")]

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        outputs = []
        for start, stop in self.bounds:
            for layer in self.features[start:stop]:
                x = layer(x)
            outputs.append(x)
        return outputs


def _conv_block(in_channels: int, out_channels: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(in_channels, out_channels, 3, padding=1, bias=False),
        nn.BatchNorm2d(out_channels),
        nn.ReLU(inplace=True),
        nn.Conv2d(out_channels, out_channels, 3, padding=1, bias=False),
        nn.BatchNorm2d(out_channels),
        nn.ReLU(inplace=True),
    )


class UNetPlusPlusDecoder(nn.Module):
    """Nested skip pathways: ``X[i][j] = conv([X[i][0], ..., X[i][j-1], up(X[i+1][j-1])])``."""

    def __init__(self, encoder_channels: list[int], decoder_channels: tuple[int, ...]) -> None:
        super().__init__()
        channels = list(decoder_channels)
        self.nodes = nn.ModuleDict()
        for j in range(1, LEVELS):
            for i in range(LEVELS - j):
                if j == 1:
                    inputs = encoder_channels[i] + encoder_channels[i + 1]
                else:
                    inputs = encoder_channels[i] + (j - 1) * channels[i] + channels[i + 1]
                self.nodes[f"{i}_{j}"] = _conv_block(inputs, channels[i])
        self.out_channels = channels[0]

    def forward(self, features: list[torch.Tensor]) -> list[torch.Tensor]:
        grid = {(i, 0): f for i, f in enumerate(features)}
        for j in range(1, LEVELS):
            for i in range(LEVELS - j):
                below = F.interpolate(
                    grid[i + 1, j - 1], size=grid[i, 0].shape[-2:], mode="bilinear", align_corners=False
                )
                grid[i, j] = self.nodes[f"{i}_{j}"](torch.cat([*(grid[i, k] for k in range(j)), below], dim=1))
        return [grid[0, j] for j in range(1, LEVELS)]


class Segmenter(nn.Module):
    """Binary object segmentation: 0-1 RGB (and the height channel, for ``rgbh``) in, one logit per
    pixel out (any input size)."""

    def __init__(self, config: SegmenterConfig = SegmenterConfig(), initial_weights: bool = True) -> None:
        super().__init__()
        self.config = config
        channels = INPUTS[config.inputs]
        self.encoder = VGGEncoder(config.encoder, config.width, channels)
        # initial_weights=False: a checkpoint's trained weights come next, the pretrained ones are not needed.
        state = load_weights(config.pretrained, ENCODERS[config.encoder][1]) if initial_weights else None
        if state is not None:
            features = {k.removeprefix("features."): v for k, v in state.items() if k.startswith("features.")}
            if channels != 3:  # ImageNet's RGB filters, and zeros for the height until training moves them
                rgb = features["0.weight"]
                features["0.weight"] = torch.cat([rgb, rgb.new_zeros(rgb.shape[0], channels - 3, *rgb.shape[2:])], 1)
            apply_weights(self.encoder.features, features, config.pretrained)
        self.decoder = UNetPlusPlusDecoder(self.encoder.channels, config.decoder_channels)
        heads = LEVELS - 1 if config.deep_supervision else 1
        self.heads = nn.ModuleList(nn.Conv2d(self.decoder.out_channels, 1, 1) for _ in range(heads))
        # The height and table channels are already scaled: only the colours get ImageNet's statistics.
        mean, std = (*IMAGENET_MEAN, *(0.0,) * (channels - 3)), (*IMAGENET_STD, *(1.0,) * (channels - 3))
        self.register_buffer("mean", torch.tensor(mean).view(1, channels, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(std).view(1, channels, 1, 1), persistent=False)

    def forward_all(self, images: torch.Tensor) -> list[torch.Tensor]:
        """Logits ``(B, 1, H, W)`` of every head (one, or four with deep supervision)."""
        size = images.shape[-2:]
        x = (images - self.mean) / self.std
        if self.config.input_size is not None:
            scale = self.config.input_size / max(size)
            x = F.interpolate(x, scale_factor=scale, mode="bilinear", align_corners=False, antialias=True)
        height, width = x.shape[-2:]
        stride = 2 ** (LEVELS - 1)
        # Pad to a multiple of the encoder's stride; crop back afterwards.
        x = F.pad(x, (0, -width % stride, 0, -height % stride), mode="replicate")
        nodes = self.decoder(self.encoder(x))[-len(self.heads) :]
        logits = [head(node)[..., :height, :width] for head, node in zip(self.heads, nodes, strict=True)]
        if (height, width) != tuple(size):
            logits = [F.interpolate(logit, size=size, mode="bilinear", align_corners=False) for logit in logits]
        return logits

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.forward_all(images)[-1]

    @torch.no_grad()
    def predict_masks(self, images: torch.Tensor, threshold: float = 0.5) -> torch.Tensor:
        """Boolean masks ``(B, H, W)``."""
        return torch.sigmoid(self(images))[:, 0] > threshold
