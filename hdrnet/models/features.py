"""Low-level feature network of the multi-exposure flow CNN (seed Fig. 2, left): two separate
streams of three convolutions, one stream per exposure role (the darker and the brighter frame
of a pair)."""

from __future__ import annotations

from torch import Tensor, nn

from hdrnet.models.layers import conv

__all__ = ["FeatureStream", "ExposureFeatures"]


class FeatureStream(nn.Module):
    """Three stride-2 convolutions; returns features at 1/2, 1/4 and 1/8 of the input.

    Args:
        channels: output channels of the three layers.
    """

    def __init__(self, channels: tuple[int, int, int] = (16, 32, 48)) -> None:
        super().__init__()
        c1, c2, c3 = channels
        self.layers = nn.ModuleList([conv(3, c1, 2), conv(c1, c2, 2), conv(c2, c3, 2)])

    def forward(self, image: Tensor) -> list[Tensor]:
        """(B, 3, H, W) -> [(B, c1, H/2, W/2), (B, c2, H/4, W/4), (B, c3, H/8, W/8)]."""
        feats = []
        x = image
        for layer in self.layers:
            x = layer(x)
            feats.append(x)
        return feats


class ExposureFeatures(nn.Module):
    """The two streams: ``dark`` for the darker frame of a pair, ``bright`` for the brighter."""

    def __init__(self, channels: tuple[int, int, int] = (16, 32, 48)) -> None:
        super().__init__()
        self.dark = FeatureStream(channels)
        self.bright = FeatureStream(channels)

    def forward(self, image: Tensor, is_dark: Tensor) -> list[Tensor]:
        """Features of each image from the stream of its role.

        Args:
            image: (B, 3, H, W).
            is_dark: (B,) bool, True where the image is the darker one of its pair.
        """
        if bool(is_dark.all()):
            return self.dark(image)
        if not bool(is_dark.any()):
            return self.bright(image)
        # mixed roles within a batch: run each stream on its own samples, then scatter back
        idx_d, idx_b = is_dark.nonzero().flatten(), (~is_dark).nonzero().flatten()
        fd, fb = self.dark(image[idx_d]), self.bright(image[idx_b])
        out = []
        for a, b in zip(fd, fb):
            x = a.new_empty((image.shape[0], *a.shape[1:]))
            x[idx_d], x[idx_b] = a, b
            out.append(x)
        return out
