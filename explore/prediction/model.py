"""The map predictor: a small fully convolutional U-Net over the coarse belief.

:class:`MapPredictor` maps the input features of :func:`explore.prediction.encoding.input_features`
``[B, 4, h, w]`` to logits of "free" ``[B, 1, h, w]``, one per pixel of ``c x c`` cells. It is
fully convolutional: any ``h``, ``w`` that are multiples of :attr:`MapPredictor.stride` work
(:func:`explore.prediction.predict.predict_free` pads for it).
"""

import copy
from dataclasses import asdict, dataclass, field

import torch
from torch import nn
from torch.nn.utils.fusion import fuse_conv_bn_eval

from explore.prediction.encoding import NUM_FEATURES

NORMS = ("batch", "group")


@dataclass
class PredictorSettings:
    """The network's shape and the resolution it works at.

    Attributes:
        cells_per_pixel: belief cells per side of one input pixel (4 = 0.25 m at 16 cells/m).
        widths: channels of each U-Net level, finest first; the net halves the resolution
            ``len(widths) - 1`` times.
        norm: ``"batch"`` (BatchNorm) or ``"group"`` (GroupNorm of 4 channels a group, the
            same in training and inference whatever the batch).
    """

    cells_per_pixel: int = 4
    widths: list[int] = field(default_factory=lambda: [16, 32, 64, 128])
    norm: str = "batch"

    def __post_init__(self) -> None:
        if not 1 <= self.cells_per_pixel <= 15:
            raise ValueError(
                f"PredictorSettings.cells_per_pixel must be in [1, 15], got {self.cells_per_pixel}"
            )
        if len(self.widths) < 1 or min(self.widths) < 1:
            raise ValueError(
                f"PredictorSettings.widths must be a non-empty list of positive ints, "
                f"got {self.widths}"
            )
        if self.norm not in NORMS:
            raise ValueError(f"PredictorSettings.norm must be one of {NORMS}, got {self.norm!r}")


def _norm(channels: int, norm: str) -> nn.Module:
    if norm == "batch":
        return nn.BatchNorm2d(channels)
    return nn.GroupNorm(max(1, channels // 4), channels)


def _double_conv(in_channels: int, out_channels: int, norm: str) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(in_channels, out_channels, 3, padding=1, bias=False),
        _norm(out_channels, norm),
        nn.ReLU(inplace=True),
        nn.Conv2d(out_channels, out_channels, 3, padding=1, bias=False),
        _norm(out_channels, norm),
        nn.ReLU(inplace=True),
    )


class MapPredictor(nn.Module):
    """U-Net: ``[B, 4, h, w]`` features -> ``[B, 1, h, w]`` logits of "free" (module docstring).

    Each level is two 3x3 conv-norm-ReLU; the encoder max-pools 2x2 between levels, the decoder
    upsamples with a 2x2 transposed conv and concatenates the skip connection. Weights are kept
    channels-last, and inputs should be too (``features.contiguous(memory_format=
    torch.channels_last)``).
    """

    def __init__(self, settings: PredictorSettings | None = None) -> None:
        super().__init__()
        self.settings = settings or PredictorSettings()
        widths = list(self.settings.widths)
        self.down = nn.ModuleList()
        in_channels = NUM_FEATURES
        for width in widths:
            self.down.append(_double_conv(in_channels, width, self.settings.norm))
            in_channels = width
        self.up = nn.ModuleList()
        self.merge = nn.ModuleList()
        for coarse, fine in zip(widths[:0:-1], widths[-2::-1], strict=True):
            self.up.append(nn.ConvTranspose2d(coarse, fine, 2, stride=2))
            self.merge.append(_double_conv(2 * fine, fine, self.settings.norm))
        self.head = nn.Conv2d(widths[0], 1, 1)
        self.to(memory_format=torch.channels_last)  # about twice as fast on CPU

    @property
    def stride(self) -> int:
        """Input sizes (pixels) must be multiples of this."""
        return 2 ** (len(self.settings.widths) - 1)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        height, width = features.shape[-2:]
        if height % self.stride or width % self.stride:
            raise ValueError(
                f"MapPredictor input sides must be multiples of {self.stride}, got "
                f"{height} x {width}"
            )
        skips = []
        x = features
        for i, level in enumerate(self.down):
            x = level(x if i == 0 else nn.functional.max_pool2d(x, 2))
            skips.append(x)
        for up, merge, skip in zip(self.up, self.merge, skips[-2::-1], strict=True):
            x = merge(torch.cat([up(x), skip], dim=1))
        return self.head(x)

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())

    def export(self) -> dict:
        """What :func:`load_predictor` needs: the settings and the weights."""
        return {"settings": asdict(self.settings), "state_dict": self.state_dict()}


def load_predictor(path, map_location: str | torch.device = "cpu") -> MapPredictor:
    """A :class:`MapPredictor` in eval mode from a file written by ``torch.save(m.export())``
    (or a training checkpoint, which holds the same two entries)."""
    saved = torch.load(path, map_location=map_location, weights_only=True)
    model = MapPredictor(PredictorSettings(**saved["settings"]))
    model.load_state_dict(saved["state_dict"])
    return model.eval()


def fold_batch_norm(model: MapPredictor) -> MapPredictor:
    """A copy of ``model`` for inference, in eval mode, with each BatchNorm folded into the
    convolution before it (a conv with a bias, the norm an identity): the same logits to float
    rounding, fewer passes over the activations. A GroupNorm model is copied as it is. The
    copy's ``state_dict`` no longer fits :func:`load_predictor`: export the original."""
    folded = copy.deepcopy(model).eval()
    if folded.settings.norm != "batch":
        return folded
    for block in [*folded.down, *folded.merge]:
        for index, layer in enumerate(block):
            if isinstance(layer, nn.BatchNorm2d):
                block[index - 1] = fuse_conv_bn_eval(block[index - 1], layer)
                block[index] = nn.Identity()
    return folded.to(memory_format=torch.channels_last)
