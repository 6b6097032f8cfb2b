"""The multi-exposure flow CNN (seed Fig. 2): low-level feature streams, a correlation layer
feeding a fusion feature network, and an expanding motion-estimation network whose combination
layers each predict a coarse flow and pass it upward."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from hdrnet.models.correlation import correlation
from hdrnet.models.features import ExposureFeatures
from hdrnet.models.layers import conv, upsample_to
from hdrnet.models.warp import resize_flow

__all__ = ["MultiExposureFlowNet"]


class _Combine(nn.Module):
    """One combination layer of the expanding network: upsample the coarser features and flow,
    join them with the skip features, predict a residual flow at this scale."""

    def __init__(self, cin_coarse: int, cin_skip: int, cout: int) -> None:
        super().__init__()
        self.up = conv(cin_coarse, cout)
        self.fuse = nn.Sequential(conv(cout + cin_skip + 2, cout), conv(cout, cout))
        self.predict = nn.Conv2d(cout, 2, 3, 1, 1)

    def forward(self, coarse: Tensor, flow: Tensor, skip: Tensor) -> tuple[Tensor, Tensor]:
        size = skip.shape[-2:]
        x = self.up(upsample_to(coarse, size))
        flow = resize_flow(flow, size)
        x = self.fuse(torch.cat([x, skip, flow], 1))
        return x, flow + self.predict(x)


class MultiExposureFlowNet(nn.Module):
    """Optical flow between two frames of different exposure.

    The input frames must have H, W divisible by :attr:`stride` (the graph pads for it).

    Args:
        feature_channels: channels of the three feature-stream layers (at 1/2, 1/4, 1/8).
        fusion_channels: channels of the fusion network at 1/8 and 1/16.
        max_displacement: correlation range in pixels at 1/8 scale (±d).

    Shape:
        forward(img_a, img_b, a_is_dark): (B, 3, H, W) x 2, (B,) ->
        list of flows a->b, coarsest first, at 1/16, 1/8, 1/4, 1/2 of the input, each
        (B, 2, h, w) in pixels of its own grid.
    """

    stride = 16

    def __init__(self, feature_channels: tuple[int, int, int] = (16, 32, 48),
                 fusion_channels: tuple[int, int] = (64, 96), max_displacement: int = 4) -> None:
        super().__init__()
        c1, c2, c3 = feature_channels
        f8, f16 = fusion_channels
        self.max_displacement = max_displacement
        ncorr = (2 * max_displacement + 1) ** 2
        self.features = ExposureFeatures(feature_channels)
        self.context = conv(c3, 32, kernel=1)
        # fusion feature network over [correlation, context of a]
        self.fuse8 = nn.Sequential(conv(ncorr + 32, f8), conv(f8, f8))
        self.fuse16 = nn.Sequential(conv(f8, f16, 2), conv(f16, f16))
        self.predict16 = nn.Conv2d(f16, 2, 3, 1, 1)
        # expanding motion-estimation network: combination layers at 1/8, 1/4, 1/2
        self.combine8 = _Combine(f16, f8, f8)
        self.combine4 = _Combine(f8, c2, c2)
        self.combine2 = _Combine(c2, c1, c1)
        # start from zero flow: a random initial flow makes every pixel look occluded
        for head in (self.predict16, self.combine8.predict, self.combine4.predict,
                     self.combine2.predict):
            nn.init.zeros_(head.weight)
            nn.init.zeros_(head.bias)

    def encode(self, image: Tensor, is_dark: Tensor) -> list[Tensor]:
        """Feature pyramid of each image from the stream of its role ((B, 3, H, W), (B,))."""
        return self.features(image, is_dark)

    def decode(self, fa: list[Tensor], fb: list[Tensor]) -> list[Tensor]:
        """Flow pyramid a->b from the two feature pyramids."""
        corr = correlation(fa[2], fb[2], self.max_displacement)  # [B, (2d+1)^2, H/8, W/8]
        x8 = self.fuse8(torch.cat([corr, self.context(fa[2])], 1))
        x16 = self.fuse16(x8)
        flow16 = self.predict16(x16)
        x, flow8 = self.combine8(x16, flow16, x8)
        x, flow4 = self.combine4(x, flow8, fa[1])
        _, flow2 = self.combine2(x, flow4, fa[0])
        return [flow16, flow8, flow4, flow2]

    def forward(self, img_a: Tensor, img_b: Tensor, a_is_dark: Tensor) -> list[Tensor]:
        return self.decode(self.encode(img_a, a_is_dark), self.encode(img_b, ~a_is_dark))
