"""Architecture-only stand-in of HDRFlow (Xu et al., CVPR 2024) for timing it beside hdrnet.

We wrote this ourselves from the layer shapes in the published model definition
(github.com/OpenImagingLab/HDRFlow, models/{model,flow,fusion}_{2E,3E}.py), so it has the same
layers, channel counts, kernel sizes, strides and resolutions, and so the same parameter count
and FLOPs. The weights are random, so it is good for speed only, never for quality.
``build(2)`` has 3,269,865 parameters and ``build(3)`` has 5,331,153, as in the public code.

One output frame is one forward over a window of 2k-1 LDR frames (k exposures), with the
reference in the middle. Nothing is cached across frames, as in the original:

* flow net: one pass predicts the flows of all 2k-2 neighbours. Its input is k-1 groups of
  (neighbour a, reference brought to a's exposure, neighbour b), where a and b share an
  exposure. It is an encoder of bottleneck residual stages at 1/2, 1/4, 1/8 and 1/16 (32, 64,
  128, 256 channels). At 1/4, 1/8 and 1/16 the average-pooled input window is fed in again.
  At 1/16, depthwise 7x7, 9x9 and 11x11 convs give large-kernel context. A decoder goes back
  up to 1/4, where three 5x5 convs output the flows, which are clamped and bilinearly
  upsampled x4 to full size. There is no cost volume or correlation, so no custom CUDA op
  needed replacing.
* warps: every neighbour is backward-warped to the reference (bilinear grid_sample).
* fusion net: a U-Net (1/2, 1/4, 1/8 and back, LeakyReLU 0.1) takes the LDR and linear HDR of
  the reference, of the warped neighbours and of the unwarped neighbours. It gives one sigmoid
  weight per HDR candidate, and the output is their normalized weighted sum.

Sizes that are not a multiple of 16 are replicate-padded (split evenly, the extra pixel at the
bottom/right) and the output is cropped back, as the original's test_2E.py/test_3E.py do
(InputPadder, divis_by=16). The training-only tone perturbation is left out (test mode does
that too), and so is the test scripts' numpy re-blend of well-exposed pixels after the network.
Given the original's weights (matched layer by layer in forward order) it computes the same
output, up to float rounding.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

STRIDE = 16  # the coarsest flow level is 1/16
GAMMA = 2.2  # the original's LDR -> linear model: ldr ** 2.2 / exposure
EV_CYCLES = {2: (-2.0, 1.0), 3: (-2.0, 0.0, 2.0)}  # the same cycles as benchmarks/speed.py


def _cba(cin: int, cout: int, k: int = 3, stride: int = 1, leaky: bool = False,
         up: bool = False) -> nn.Sequential:
    """Conv (or a 4x4 stride-2 transposed conv when ``up``), then BatchNorm, then (Leaky)ReLU."""
    conv = (nn.ConvTranspose2d(cin, cout, 4, 2, 1) if up
            else nn.Conv2d(cin, cout, k, stride, k // 2))
    act = nn.LeakyReLU(0.1, inplace=True) if leaky else nn.ReLU(inplace=True)
    return nn.Sequential(conv, nn.BatchNorm2d(cout), act)


def _merge(c: int) -> nn.Sequential:
    """Fold two concatenated c-channel maps back to c channels: 1x1, then 3x3."""
    return nn.Sequential(_cba(2 * c, c, 1), _cba(c, c, 3))


class _Bottleneck(nn.Module):
    """1x1 -> 3x3 (strided) -> 1x1 residual block. The shortcut is a strided 1x1 when it downsamples."""

    def __init__(self, cin: int, cout: int, stride: int):
        super().__init__()
        mid = cout // 4
        self.body = nn.Sequential(_cba(cin, mid, 1), _cba(mid, mid, 3, stride), _cba(mid, cout, 1))
        self.skip = (nn.Identity() if stride == 1
                     else nn.Sequential(nn.Conv2d(cin, cout, 1, stride), nn.BatchNorm2d(cout)))

    def forward(self, x):
        return F.relu(self.body(x) + self.skip(x))


class _FlowNet(nn.Module):
    WIDTHS = (32, 64, 128, 256)  # stages at 1/2, 1/4, 1/8, 1/16

    def __init__(self, groups: int, head_width: int, max_flow: float):
        super().__init__()
        cin, widths = 9 * groups, self.WIDTHS
        self.stem = _cba(cin, widths[0], 7, 2)
        self.stages = nn.ModuleList(
            nn.Sequential(_Bottleneck(a, b, 1 if i == 0 else 2), _Bottleneck(b, b, 1))
            for i, (a, b) in enumerate(zip((widths[0],) + widths[:-1], widths)))
        self.pooled = nn.ModuleList(_cba(cin, c) for c in widths[1:])  # pooled window -> c
        self.pooled_merge = nn.ModuleList(_merge(c) for c in widths[1:])
        c = widths[-1]
        self.context = nn.ModuleList(nn.Conv2d(c, c, k, padding=k // 2, groups=c) for k in (7, 9, 11))
        self.context_merge = nn.Conv2d(3 * c, c, 1)
        self.ups = nn.ModuleList([_cba(256, 128, up=True), _cba(128, 64, up=True)])
        self.up_merge = nn.ModuleList([_merge(128), _merge(64)])
        self.head = nn.Sequential(
            nn.Conv2d(64, head_width, 5, padding=2), nn.ReLU(inplace=True),
            nn.Conv2d(head_width, head_width, 5, padding=2), nn.ReLU(inplace=True),
            nn.Conv2d(head_width, 4 * groups, 5, padding=2))
        self.max_flow = max_flow

    def forward(self, x):
        f, skips = self.stem(x), []
        for i, stage in enumerate(self.stages):
            f = stage(f)
            if i > 0:  # levels 1/4, 1/8, 1/16
                pooled = self.pooled[i - 1](F.avg_pool2d(x, 2 ** (i + 1)))
                f = self.pooled_merge[i - 1](torch.cat([f, pooled], 1))
            skips.append(f)
        f = F.relu(f + self.context_merge(torch.cat([conv(f) for conv in self.context], 1)))
        for up, merge, skip in zip(self.ups, self.up_merge, (skips[2], skips[1])):
            f = merge(torch.cat([skip, up(f)], 1))
        flow = self.head(f).clamp(-self.max_flow, self.max_flow)  # 1/4 resolution, in its pixels
        return 4.0 * F.interpolate(flow, scale_factor=4, mode="bilinear", align_corners=True)


class _FusionNet(nn.Module):
    def __init__(self, cin: int, n_weights: int, width: int):
        super().__init__()
        q, h = width // 4, width // 2
        self.enc = nn.ModuleList([  # 1/2, 1/4, 1/8
            nn.Sequential(_cba(cin, q, 3, 2, True), _cba(q, q, leaky=True)),
            nn.Sequential(_cba(q, h, 3, 2, True), _cba(h, h, leaky=True)),
            nn.Sequential(_cba(h, width, 3, 2, True), _cba(width, width, leaky=True))])
        self.up8, self.dec4 = _cba(width, h, leaky=True, up=True), _cba(2 * h, h, leaky=True)
        self.up4, self.dec2 = _cba(h, 64, leaky=True, up=True), _cba(64 + q, 64, leaky=True)
        self.up2 = _cba(64, 64, leaky=True, up=True)
        self.out = nn.Conv2d(64, n_weights, 3, padding=1)

    def forward(self, x, hdrs):  # hdrs: (B, n_weights, 3, H, W)
        e2 = self.enc[0](x)
        e4 = self.enc[1](e2)
        f = self.dec4(torch.cat([self.up8(self.enc[2](e4)), e4], 1))
        f = self.dec2(torch.cat([self.up4(f), e2], 1))
        w = torch.sigmoid(self.out(self.up2(f))).unsqueeze(2)
        return (w * hdrs).sum(1) / (w.sum(1) + 1e-8)


def _to_linear(ldr, exposure):
    return ldr.clamp(0, 1) ** GAMMA / exposure


def _warp(img, flow):
    """Backward-warp img (B, C, H, W) by flow (B, 2, H, W) in pixels. As published, the grid is
    normalized by (size - 1) but sampled with align_corners=False (half a pixel off; kept)."""
    h, w = img.shape[-2:]
    ys, xs = torch.meshgrid(torch.arange(h, device=img.device, dtype=img.dtype),
                            torch.arange(w, device=img.device, dtype=img.dtype), indexing="ij")
    gx = (xs + flow[:, 0]) * (2 / (w - 1)) - 1
    gy = (ys + flow[:, 1]) * (2 / (h - 1)) - 1
    return F.grid_sample(img, torch.stack([gx, gy], -1), mode="bilinear", padding_mode="zeros",
                         align_corners=False)


class HDRFlowArch(nn.Module):
    def __init__(self, num_exposures: int):
        super().__init__()
        if num_exposures not in (2, 3):
            raise ValueError(f"HDRFlow is defined for 2 or 3 exposures, got {num_exposures}")
        k = self.k = num_exposures
        n_cand = 1 + 2 * (2 * k - 2)  # reference + warped and unwarped neighbours: 5 or 9
        self.flow = _FlowNet(k - 1, 64 if k == 2 else 128, 100.0 if k == 2 else 64.0)
        self.fusion = _FusionNet(6 * n_cand, n_cand, 128 if k == 2 else 256)

    def forward(self, ldrs, exposures):
        """ldrs: (B, 2k-1, 3, H, W) in [0, 1], reference in the middle; exposures: (B, 2k-1)
        linear exposure times. Returns the reference's linear HDR frame, (B, 3, H, W)."""
        k, (h, w) = self.k, ldrs.shape[-2:]
        ph, pw = -h % STRIDE, -w % STRIDE
        x = F.pad(ldrs.flatten(1, 2), (pw // 2, pw - pw // 2, ph // 2, ph - ph // 2), "replicate")
        x = x.unflatten(1, (2 * k - 1, 3))
        e = exposures[:, :, None, None, None]
        c = k - 1
        ref = x[:, c]
        # group g pairs frames g and g+k (same exposure) with the reference brought to it
        groups = [(g, g + k) for g in range(k - 1)]
        flow_in = [torch.cat([x[:, a], (ref * (e[:, a] / e[:, c]) ** (1 / GAMMA)).clamp(0, 1),
                              x[:, b]], 1) for a, b in groups]
        flows = self.flow(torch.cat(flow_in, 1)).unflatten(1, (-1, 2))  # (B, 2k-2, 2, H, W)
        nbrs = [i for ab in groups for i in ab]  # in the flows' order
        warped = _warp(x[:, nbrs].flatten(0, 1), flows.flatten(0, 1)).unflatten(0, (-1, len(nbrs)))
        ldr_c = torch.cat([ref[:, None], warped, x[:, nbrs]], 1)  # the candidates' LDRs
        hdr_c = _to_linear(ldr_c, torch.cat([e[:, c:c + 1], e[:, nbrs], e[:, nbrs]], 1))
        # channels in the published order: for 2 exposures all HDRs, then all LDRs; for 3, an
        # (LDR, HDR) pair per candidate (so the original's trained weights would fit)
        fused_in = (torch.stack([hdr_c, ldr_c], 1) if k == 2 else torch.stack([ldr_c, hdr_c], 2))
        out = self.fusion(fused_in.flatten(1, 3), hdr_c)
        return out[..., ph // 2: ph // 2 + h, pw // 2: pw // 2 + w]


def build(num_exposures: int) -> nn.Module:
    """The HDRFlow architecture for 2 or 3 exposures with random weights, in eval mode."""
    return HDRFlowArch(num_exposures).eval()


def frame_inputs(num_exposures: int, height: int, width: int, seed: int = 0) -> tuple:
    """What one output frame's forward needs: a window of 2k-1 random LDR frames (B=1) and their
    exposure times, on the EV cycle with the reference in the middle."""
    k = num_exposures
    ldrs = torch.rand(1, 2 * k - 1, 3, height, width, generator=torch.Generator().manual_seed(seed))
    exposures = torch.tensor([[2.0 ** EV_CYCLES[k][i % k] for i in range(2 * k - 1)]])
    return ldrs, exposures


if __name__ == "__main__":
    for k in (2, 3):
        print(f"{k} exposures: {sum(p.numel() for p in build(k).parameters()):,} parameters")
