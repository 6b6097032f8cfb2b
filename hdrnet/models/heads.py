"""The refinement head (the learned stand-in for minimising the seed's Eq. 1) and the merge head.

Both run a small U-Net at reduced resolution (``scale``) and output per-pixel blend weights
(softmax over candidates, added to a hand-made prior so that an untrained head already does the
classical thing) plus a bounded residual; weights are upsampled and applied at full resolution,
so detail comes from the full-resolution candidates.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn

from hdrnet.models.layers import conv, crop_to, downsample, pad_to_multiple, upsample_to

__all__ = ["HeadUNet", "RefineHead", "MergeHead"]

#: bound of the refinement residual, in canonical code values
REFINE_RESIDUAL = 0.05
#: bound of the merge residual, as a log-gain on HDR (exp(±0.25) = -22 % .. +28 %)
MERGE_RESIDUAL = 0.25
#: floor of prior weights, keeps log finite (below the merge's dark tie-break, 1e-3)
PRIOR_EPS = 1e-6


class HeadUNet(nn.Module):
    """Three-level U-Net: (B, cin, h, w) -> (B, cout, h, w); h, w padded to a multiple of 4."""

    def __init__(self, cin: int, cout: int, channels: tuple[int, int, int] = (24, 32, 48)) -> None:
        super().__init__()
        c0, c1, c2 = channels
        self.enc0 = conv(cin, c0)
        self.enc1 = nn.Sequential(conv(c0, c1, 2), conv(c1, c1))
        self.enc2 = nn.Sequential(conv(c1, c2, 2), conv(c2, c2))
        self.dec1 = conv(c2 + c1, c1)
        self.dec0 = conv(c1 + c0, c0)
        self.out = nn.Conv2d(c0, cout, 3, 1, 1)
        nn.init.zeros_(self.out.weight)  # start from the prior
        nn.init.zeros_(self.out.bias)

    def forward(self, x: Tensor) -> Tensor:
        x, size = pad_to_multiple(x, 4)
        layout = torch.contiguous_format
        if self.enc0[0].weight.is_contiguous(memory_format=torch.channels_last):
            layout = torch.channels_last  # match channels-last weights
        x = x.contiguous(memory_format=layout)

        def up(y: Tensor, like: Tensor) -> Tensor:
            # in the skip's layout, so the concatenation keeps it: concatenating mixed layouts
            # gives a standard-layout tensor that the next convolution converts back, a copy
            # of both parts (the heads' U-Net at 480x272: 129 -> 114 ms, bit-identical)
            return upsample_to(y, like.shape[-2:]).contiguous(memory_format=layout)

        e0 = self.enc0(x)
        e1 = self.enc1(e0)
        e2 = self.enc2(e1)
        d1 = self.dec1(torch.cat([up(e2, e1), e1], 1))
        d0 = self.dec0(torch.cat([up(d1, e0), e0], 1))
        # out in the standard layout: the heads' full-resolution work after it (upsampling,
        # softmax, tanh on channel slices) has no fast path for channels-last slices
        return crop_to(self.out(d0), size).contiguous()


def _blend(logits: Tensor, candidates: Sequence[Tensor], gains: Tensor | None = None,
           weights: bool = False) -> Tensor | tuple[Tensor, Tensor]:
    """Softmax-weighted sum of M candidates, each (B, C, H, W), with logits (B, M, H, W);
    ``gains`` (B, M) scale each candidate (folded into its weight). -> (B, C, H, W); with
    ``weights``, also the softmax weights (B, M, H, W), detached (for the noise map).

    Accumulated candidate by candidate: no (B, M, C, H, W) stack is built or multiplied, which
    halves the full-resolution memory traffic of the blend."""
    if isinstance(candidates, Tensor):  # a (B, M, C, H, W) stack: its M candidates
        candidates = candidates.unbind(1)
    if len(candidates) != logits.shape[1]:
        raise ValueError(f"{len(candidates)} candidates for {logits.shape[1]} weight maps")
    w = torch.softmax(logits, dim=1)
    shares = w.detach() if weights else None
    if gains is not None:
        w = w * gains.view(*gains.shape, 1, 1)
    out = w[:, :1] * candidates[0]
    for i in range(1, len(candidates)):
        out = out.addcmul_(w[:, i : i + 1], candidates[i])  # autograd keeps w and c, not out
    return out if shares is None else (out, shares)


def _downsampled(parts: Sequence[Tensor], scale: int) -> tuple[Tensor, tuple[int, int]]:
    """The channel concatenation of ``parts`` (B, C_i, H, W) at 1/scale (each padded to a
    multiple of ``scale``), and the padded full size: the same values as downsampling their
    full-resolution concatenation, without building it."""
    small = []
    for part in parts:
        part, _ = pad_to_multiple(part, scale)
        small.append(downsample(part, scale))
    return torch.cat(small, 1), part.shape[-2:]


def _run_unet(net: HeadUNet, parts: Sequence[Tensor], scale: int) -> Tensor:
    """``net`` on ``parts`` at 1/scale, its output upsampled back to the parts' size."""
    size = parts[0].shape[-2:]
    small, padded = _downsampled(parts, scale)
    return crop_to(upsample_to(net(small), padded), size)


class RefineHead(nn.Module):
    """Reconstructs one missing exposure L from two occlusion-fixed warped neighbours of that
    exposure and the reference matched to it (all in canonical codes).

    Candidates: warp a, warp b, reference matched. Prior: each warp weighted by its visibility;
    the matched reference only where both warps are occluded.

    Args:
        scale: the head runs at 1/scale of the frame.
        channels: U-Net channels.
    """

    num_inputs = 12  # ref matched 3 + two warps 6 + two masks 2 + EV gap 1

    def __init__(self, scale: int = 2, channels: tuple[int, int, int] = (24, 32, 48)) -> None:
        super().__init__()
        self.scale = scale
        self.net = HeadUNet(self.num_inputs, 3 + 3, channels)

    def forward(self, ref_matched: Tensor, warp_a: Tensor, warp_b: Tensor, occ_a: Tensor,
                occ_b: Tensor, ev_gap: Tensor, learned: bool = True,
                scale: int | None = None, weights: bool = False) -> Tensor | tuple[Tensor, Tensor]:
        """All images (B, C, H, W) in canonical codes; masks (B, 1, H, W); ev_gap (B,) = EV of
        the missing exposure minus the reference's. ``learned=False`` uses the prior alone;
        ``scale`` overrides the head's resolution divisor for this call.

        Returns:
            L, (B, 3, H, W) canonical codes in [0, 1]; with ``weights``, also the blend's
            weights (B, 3, H, W) over [warp a, warp b, matched reference], detached (what L is
            made of, for the merge's noise map).
        """
        prior = torch.cat([
            torch.log(1.0 - occ_a + PRIOR_EPS),
            torch.log(1.0 - occ_b + PRIOR_EPS),
            torch.log(occ_a * occ_b + PRIOR_EPS),
        ], 1)  # [B, 3, H, W]
        candidates = [warp_a, warp_b, ref_matched]
        if not learned:
            return _blend(prior, candidates, weights=weights)
        gap = ev_gap.view(-1, 1, 1, 1).expand_as(occ_a) / 4.0
        out = _run_unet(self.net, [ref_matched, warp_a, warp_b, occ_a, occ_b, gap],
                        self.scale if scale is None else int(scale))
        logits, residual = out[:, :3], out[:, 3:]
        blended = _blend(prior + logits, candidates, weights=weights)
        blended, w = blended if weights else (blended, None)
        out = (blended + REFINE_RESIDUAL * torch.tanh(residual)).clamp(0.0, 1.0)
        return out if w is None else (out, w)


class MergeHead(nn.Module):
    """Per-pixel weights over linear HDR candidates plus a bounded residual -> HDR (EV-0 units).

    Args:
        num_exposures: K; candidates are the reference, the K-1 reconstructed exposures and
            the 2(K-1) warped neighbours.
        scale: the head runs at 1/scale of the frame.
    """

    def __init__(self, num_exposures: int = 2, scale: int = 2,
                 channels: tuple[int, int, int] = (24, 32, 48)) -> None:
        super().__init__()
        k = num_exposures - 1
        self.num_candidates = 1 + 3 * k
        self.scale = scale
        # ref 3 + L codes 3k + masks 2k + EV gaps k
        self.net = HeadUNet(3 + 6 * k, self.num_candidates + 3, channels)

    def forward(self, hdrs: Sequence[Tensor], prior: Tensor, features: Sequence[Tensor],
                learned: bool = True, scale: int | None = None,
                gains: Tensor | None = None, weights: bool = False
                ) -> Tensor | tuple[Tensor, Tensor]:
        """
        Args:
            hdrs: M candidates, each (B, 3, H, W) linear values (HDR once times ``gains``).
            prior: (B, M, H, W) prior weights in [0, 1].
            features: the head's inputs, (B, F_i, H, W) each (concatenated at 1/scale).
            learned: False uses the prior alone (a classical weighted merge).
            scale: the head's resolution divisor for this call (default its own).
            gains: (B, M) factors that bring each candidate to EV-0 units (e.g. 2^-EV of a
                linear exposure); None: the candidates are HDR already.
            weights: also return the blend's softmax weights (B, M, H, W), detached (for
                the noise map; the gain residual moves signal and noise alike).

        Returns:
            (B, 3, H, W) HDR, >= 0 (and with ``weights``, the weights).
        """
        logits = torch.log(prior + PRIOR_EPS)
        if not learned:
            return _blend(logits, hdrs, gains, weights)
        if isinstance(features, Tensor):  # one (B, F, H, W) tensor
            features = [features]
        out = _run_unet(self.net, features, self.scale if scale is None else int(scale))
        merged = _blend(logits + out[:, : self.num_candidates], hdrs, gains, weights)
        merged, w = merged if weights else (merged, None)
        merged = merged * torch.exp(MERGE_RESIDUAL * torch.tanh(out[:, self.num_candidates:]))
        return merged if w is None else (merged, w)
