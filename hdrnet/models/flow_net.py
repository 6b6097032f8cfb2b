"""The multi-exposure flow CNN (seed Fig. 2): low-level feature streams, a correlation layer
feeding a fusion feature network, and an expanding motion-estimation network whose combination
layers each predict a flow and pass it upward.

Beyond the seed (FlowNetC-style), every combination layer also sees a local cost volume between
the reference's features and the neighbour's features warped by the flow so far (PWC-Net's
coarse-to-fine warping), and every level starts from the soft-argmax of its cost volume, so the
layers only learn corrections. Without this the expanding layers see the neighbour only through
the coarse flow and cannot correct it: on a fixed batch, flow-loss-only, 60 Adam steps moved the
end-point error from 5.7 to 5.4 px, this design from 5.7 to 3.4 px
(benchmarks/flow_overfit.py).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from hdrnet.models.correlation import correlation, soft_argmax
from hdrnet.models.features import ExposureFeatures
from hdrnet.models.layers import conv, upsample_to
from hdrnet.models.warp import backward_warp, resize_flow

__all__ = ["MultiExposureFlowNet"]

#: initial inverse temperature of the soft-argmax over cosine similarities in [-1, 1]
SOFTMAX_SHARPNESS = 10.0
#: range of the local cost volumes of the combination layers, in pixels of their level
LOCAL_DISPLACEMENT = 2


def _normalize(f: Tensor) -> Tensor:
    """Unit-length feature vectors, so correlations are cosine similarities."""
    # F.normalize's x / max(||x||, eps), with the norm as a plain sum of squares: 4x faster here
    # than torch.linalg.vector_norm over the channel dim (within 1.2e-7)
    return f / f.pow(2).sum(1, keepdim=True).sqrt().clamp_min(1e-6)


class _Combine(nn.Module):
    """One combination layer of the expanding network: upsample the coarser features and flow,
    warp the neighbour's features by it, and predict the flow at this scale as the upsampled
    flow + the soft-argmax of the local cost + a learned residual."""

    def __init__(self, cin_coarse: int, cin_skip: int, cout: int,
                 displacement: int = LOCAL_DISPLACEMENT) -> None:
        super().__init__()
        self.displacement = displacement
        ncost = (2 * displacement + 1) ** 2
        self.up = conv(cin_coarse, cout)
        self.fuse = nn.Sequential(conv(cout + cin_skip + ncost + 4, cout), conv(cout, cout))
        self.predict = nn.Conv2d(cout, 2, 3, 1, 1)
        self.log_sharpness = nn.Parameter(torch.tensor(math.log(SOFTMAX_SHARPNESS)))

    def forward(self, coarse: Tensor, flow: Tensor, skip_a: Tensor, skip_b: Tensor
                ) -> tuple[Tensor, Tensor]:
        size = skip_a.shape[-2:]
        x = self.up(upsample_to(coarse, size))
        flow = resize_flow(flow, size)
        warped_b = backward_warp(skip_b, flow)  # the neighbour's features, aligned so far
        cost = correlation(_normalize(skip_a), _normalize(warped_b), self.displacement)
        delta = soft_argmax(cost, self.displacement, self.log_sharpness.exp())
        x = self.fuse(torch.cat([x, skip_a, cost, flow, delta], 1))
        return x, flow + delta + self.predict(x)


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
        self.log_sharpness = nn.Parameter(torch.tensor(math.log(SOFTMAX_SHARPNESS)))
        # fusion feature network over [correlation, context of a, its soft-argmax flow]
        self.fuse8 = nn.Sequential(conv(ncorr + 32 + 2, f8), conv(f8, f8))
        self.fuse16 = nn.Sequential(conv(f8, f16, 2), conv(f16, f16))
        self.predict16 = nn.Conv2d(f16, 2, 3, 1, 1)
        self.predict8 = nn.Conv2d(2 * f8, 2, 3, 1, 1)
        # expanding motion-estimation network: combination layers at 1/4 and 1/2
        self.up8 = conv(f16, f8)
        self.combine4 = _Combine(2 * f8, c2, c2)
        self.combine2 = _Combine(c2, c1, c1)
        # start from the soft-argmax flows: learned corrections begin at zero
        for head in (self.predict16, self.predict8, self.combine4.predict,
                     self.combine2.predict):
            nn.init.zeros_(head.weight)
            nn.init.zeros_(head.bias)

    def encode(self, image: Tensor, is_dark: Tensor) -> list[Tensor]:
        """Feature pyramid of each image from the stream of its role ((B, 3, H, W), (B,))."""
        return self.features(image, is_dark)

    def decode(self, fa: list[Tensor], fb: list[Tensor]) -> list[Tensor]:
        """Flow pyramid a->b from the two feature pyramids."""
        d = self.max_displacement
        corr = correlation(_normalize(fa[2]), _normalize(fb[2]), d)  # [B, (2d+1)^2, H/8, W/8]
        flow8 = soft_argmax(corr, d, self.log_sharpness.exp())  # [B, 2, H/8, W/8]
        x8 = self.fuse8(torch.cat([corr, self.context(fa[2]), flow8], 1))
        x16 = self.fuse16(x8)
        coarse = self.predict16(x16)  # a coarse correction, passed upward
        flow16 = resize_flow(flow8, x16.shape[-2:]) + coarse
        x8 = torch.cat([x8, self.up8(upsample_to(x16, x8.shape[-2:]))], 1)
        flow8 = flow8 + resize_flow(coarse, x8.shape[-2:]) + self.predict8(x8)
        x, flow4 = self.combine4(x8, flow8, fa[1], fb[1])
        _, flow2 = self.combine2(x, flow4, fa[0], fb[0])
        return [flow16, flow8, flow4, flow2]

    def forward(self, img_a: Tensor, img_b: Tensor, a_is_dark: Tensor) -> list[Tensor]:
        return self.decode(self.encode(img_a, a_is_dark), self.encode(img_b, ~a_is_dark))
