"""How fast the flow CNN can learn: flow-loss-only Adam steps on one fixed batch of synthetic
windows; prints the end-point error every 10 steps.

    python benchmarks/flow_overfit.py [--steps 60] [--lr 5e-4]

Used to choose the decoder design (see hdrnet/models/flow_net.py): the seed's FlowNetC-style
expanding layers (git 9513667) went 5.71 -> 5.40 px in 60 steps; with soft-argmax starts and
warped local cost volumes 5.71 -> 3.40 px (one thread, the same batch and seed).
"""

from __future__ import annotations

import argparse
import sys

import torch


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--steps", type=int, default=60)
    p.add_argument("--lr", type=float, default=5e-4)
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args(argv)
    from torch.utils.data import default_collate

    from hdrnet.data.datasets import SyntheticHDRVideoDataset
    from hdrnet.losses import HDRLoss
    from hdrnet.metrics import epe
    from hdrnet.models import HDRNet
    from hdrnet.models.inputs import Frames

    torch.set_num_threads(args.threads)
    ds = SyntheticHDRVideoDataset(4, size=128, seed=11)
    batch = default_collate([ds[i] for i in range(4)])
    torch.manual_seed(0)
    net = HDRNet()
    loss_fn = HDRLoss(hdr=0, missing=0, ec_grad=0, ec_motion=0, et=0, flow=1.0)
    opt = torch.optim.Adam(net.parameters(), lr=args.lr)
    idx = [0, 2]
    for step in range(args.steps + 1):
        out = net(Frames.of(batch), flow_levels=True)
        loss = loss_fn(out, batch, net)["loss"]
        if step % 10 == 0:
            err = epe(out["flow_ref_to"][:, idx].flatten(0, 1),
                      batch["flow_ref_to"][:, idx].flatten(0, 1)).mean()
            print(f"step {step:3d}  EPE {err.item():.2f} px")
        opt.zero_grad()
        loss.backward()
        opt.step()
    return 0


if __name__ == "__main__":
    sys.exit(main())
