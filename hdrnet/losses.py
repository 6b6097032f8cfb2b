"""Training losses: the seed's energy terms (Eq. 1-3) and an HDR loss against ground truth, each a
named, weighted term.

Terms (weights are constructor arguments, set in the config; a weight of 0 skips a term):
    hdr        L1 between μ-law tone-mapped prediction and ground truth (DESIGN.md).
    missing    L1 between each reconstructed exposure L and the true missing exposure of the same
               instant, where the data has it (synthetic data does).
    ec_grad    E_c, first part (Eq. 2): α-weighted squared distance between the gradients of the
               reference F_n (exposure-matched to L) and L; α = both well exposed.
    ec_motion  E_c, second part: β-weighted motion between F_n and L, measured by the same flow
               CNN; β = reliability of that flow (forward-backward consistent).
    et         E_t (Eq. 3): distance between L and its same-exposure neighbours warped onto the
               reference, outside occlusions.
    flow       multi-scale end-point error against ground-truth flow, where the data has it.
"""

from __future__ import annotations

import contextlib
from typing import Iterator

import torch
from kornia.filters import spatial_gradient
from torch import Tensor, nn

from hdrnet.models.network import CANONICAL, HDRNet
from hdrnet.models.occlusion import occlusion_mask
from hdrnet.photometry import mu_law, normalize_hdr, well_exposedness

__all__ = ["HDRLoss"]

#: Charbonnier ε (robust L1), as in PWC-Net / UnFlow photometric losses
CHARBONNIER_EPS = 1e-3


@contextlib.contextmanager
def _frozen(module: nn.Module) -> Iterator[None]:
    """Parameters of ``module`` leave the autograd graph built inside (inputs stay in it)."""
    flags = [(p, p.requires_grad) for p in module.parameters()]
    for p, _ in flags:
        p.requires_grad_(False)
    try:
        yield
    finally:
        for p, flag in flags:
            p.requires_grad_(flag)


def _charbonnier(x: Tensor) -> Tensor:
    return (x.pow(2) + CHARBONNIER_EPS**2).sqrt()


class HDRLoss(nn.Module):
    """Weighted sum of the named terms; ``forward`` returns a dict with each term and ``loss``.

    Args:
        hdr, missing, ec_grad, ec_motion, et, flow: term weights.
        hdr_linear: weight of an L1 term on the normalised *linear* HDR (h = H / s clipped to
            [0, 1]): the μ-law term compresses highlights ~log(1 + μ) = 8.5x below shadows'
            weight, so errors in clipped-and-reconstructed highlights barely count there.
        hdr_linear_mse: weight of a squared-error term on the same normalised linear HDR: what
            PSNR-L measures, so the largest (highlight) errors count most. Its values are small
            (an MSE of 1.6e-4 is 38 dB PSNR-L): at weight 20 (configs/heads_2exp_mse.yaml) it is
            about the μ-law term's size on the shipped model's training windows.
        flow_level_weights: weights of the flow pyramid levels, coarsest first; every level is
            upsampled and scored in full-resolution pixels, so the finest weighs most.
        well_exposed_sigma: σ of the well-exposedness weight in α (Mertens et al.: 0.2).
        ec_motion_scale: the E_c motion term runs the flow CNN at 1/ec_motion_scale of its
            usual resolution (2: a quarter of the cost; the term only has to see motion).
    """

    def __init__(self, hdr: float = 1.0, missing: float = 0.5, ec_grad: float = 1.0,
                 ec_motion: float = 0.01, et: float = 0.1, flow: float = 0.01,
                 flow_level_weights: tuple[float, ...] = (0.1, 0.2, 0.3, 0.4),
                 well_exposed_sigma: float = 0.2, ec_motion_scale: int = 2,
                 hdr_linear: float = 0.0, hdr_linear_mse: float = 0.0) -> None:
        super().__init__()
        self.weights = {"hdr": hdr, "missing": missing, "ec_grad": ec_grad,
                        "ec_motion": ec_motion, "et": et, "flow": flow, "hdr_linear": hdr_linear,
                        "hdr_linear_mse": hdr_linear_mse}
        self.flow_level_weights = list(flow_level_weights)
        self.well_exposed_sigma = well_exposed_sigma
        self.ec_motion_scale = int(ec_motion_scale)

    @property
    def needs_flow_levels(self) -> bool:
        return self.weights["flow"] > 0

    def forward(self, out: dict, batch: dict, net: HDRNet, flow_scale: int | None = None
                ) -> dict[str, Tensor]:
        """Args:
            out: the network's outputs (see :meth:`HDRNet.reconstruct`).
            batch: the data (``ldr``, ``lin``, ``ev``, ``hdr``; optionally ``oracle_lin``,
                ``flow_ref_to``, ``flow_to_ref``, ``occ_ref_to``, ``has_flow``).
            net: the network, whose flow CNN measures the E_c motion term.
            flow_scale: the flow CNN's resolution divisor in the step that made ``out``
                (default the network's own); the E_c motion term measures at
                ``ec_motion_scale`` times it.
        """
        terms = self.hdr_terms(out["hdr"], batch)
        missing = out["missing"]  # [B, k, 3, H, W] canonical codes
        flat = missing.flatten(0, 1)
        if "oracle_lin" in batch:
            target = CANONICAL.forward(batch["oracle_lin"]).flatten(0, 1)
            terms["missing"] = (flat - target).abs().mean()
        terms["ec_grad"] = self._ec_grad(out["ref_matched"].flatten(0, 1), flat)
        if self.weights["ec_motion"] > 0:
            terms["ec_motion"] = self._ec_motion(out, batch, net, flow_scale or net.flow_scale)
        terms["et"] = self._et(out)
        if self.needs_flow_levels and "flow_levels_ref_to" in out and "flow_ref_to" in batch:
            terms["flow"] = self._flow(out, batch)
        return self.weighted(terms)

    def weighted(self, terms: dict[str, Tensor]) -> dict[str, Tensor]:
        """``terms`` with their weighted sum added as ``loss``."""
        terms["loss"] = sum(self.weights[name] * value for name, value in terms.items())
        return terms

    def hdr_terms(self, hdr: Tensor, batch: dict) -> dict[str, Tensor]:
        """The terms on the HDR result alone (``hdr``, and ``hdr_linear``, ``hdr_linear_mse``
        where weighted), unweighted: what a merge head trained on its own is scored by."""
        terms: dict[str, Tensor] = {}
        ev_min = batch["ev"].amin(1)
        pred_h, gt_h = normalize_hdr(hdr, ev_min), normalize_hdr(batch["hdr"], ev_min)
        terms["hdr"] = (mu_law(pred_h) - mu_law(gt_h)).abs().mean()
        linear_err = pred_h - gt_h  # the linear terms' error (normalised HDR)
        if self.weights["hdr_linear"] > 0:
            terms["hdr_linear"] = linear_err.abs().mean()
        if self.weights["hdr_linear_mse"] > 0:
            terms["hdr_linear_mse"] = linear_err.square().mean()
        return terms

    def _ec_grad(self, ref_matched: Tensor, missing: Tensor) -> Tensor:
        """α d(∇F_n, ∇L): gradients compared where both are well exposed."""
        alpha = (well_exposedness(ref_matched, self.well_exposed_sigma)
                 * well_exposedness(missing, self.well_exposed_sigma)).detach()
        g_ref = spatial_gradient(ref_matched)  # [B, 3, 2, H, W]
        g_l = spatial_gradient(missing)
        d = (g_ref - g_l).pow(2).sum(2)  # [B, 3, H, W]
        return (alpha * d).mean()

    def _ec_motion(self, out: dict, batch: dict, net: HDRNet, flow_scale: int) -> Tensor:
        """β m(F_n, L): the flow CNN between the reference and L should find no motion."""
        b, k = out["missing_ev"].shape
        c = batch["ev"].shape[1] // 2
        ev_ref = batch["ev"][:, c].repeat(k)
        ev_l = out["missing_ev"].transpose(0, 1).flatten()
        lin_ref = batch["lin"][:, c].repeat(k, 1, 1, 1)
        ldr_ref = batch["ldr"][:, c].repeat(k, 1, 1, 1)
        code_l = out["missing"].transpose(0, 1).flatten(0, 1)
        lin_l = CANONICAL.inverse(code_l)
        # the flow CNN only measures here: its weights stay out of this term's graph, so the
        # term moves L towards the reference and cannot teach the CNN to report no motion
        with _frozen(net.flow_net):
            f_rl, f_lr, _ = net.pair_flows(lin_ref, ev_ref, ldr_ref, lin_l, ev_l, code_l,
                                           flow_scale=flow_scale * self.ec_motion_scale)
        beta = (1.0 - occlusion_mask(f_rl, f_lr)).detach()
        return (beta * _charbonnier(f_rl).sum(1, keepdim=True)).mean()

    def _et(self, out: dict) -> Tensor:
        """E_t: L against its same-exposure neighbours warped onto the reference, where visible."""
        missing = out["missing"].unsqueeze(2)  # [B, k, 1, 3, H, W]
        vis = 1.0 - out["occlusion"]  # [B, k, 2, 1, H, W]
        d = _charbonnier(missing - out["warped"]) * vis
        return d.sum() / (vis.sum() * 3).clamp_min(1.0)

    def _flow(self, out: dict, batch: dict) -> Tensor:
        """Multi-scale EPE of the reference<->neighbour flows (both directions)."""
        has = batch.get("has_flow")
        valid = torch.ones_like(batch["ev"][:, 0]) if has is None else has.to(batch["ev"].dtype)
        if valid.sum() == 0:
            return batch["ev"].new_zeros(())
        n = batch["ev"].shape[1]
        c = n // 2
        idx = [i for i in range(n) if i != c]
        total = batch["ev"].new_zeros(())
        for key in ("ref_to", "to_ref"):
            gt = batch[f"flow_{key}"][:, idx]  # [B, N-1, 2, H, W]
            for w, level in zip(self.flow_level_weights, out[f"flow_levels_{key}"]):
                err = (level[:, idx] - gt).pow(2).sum(2).add(1e-8).sqrt()  # [B, N-1, H, W]
                per_sample = err.flatten(1).mean(1)
                total = total + w * (per_sample * valid).sum() / valid.sum()
        return total / 2
