"""Training throughput: windows per second of a training config, and of variants of it, side by
side in one run.

    python benchmarks/train_speed.py                                   # train_2exp, all variants
    python benchmarks/train_speed.py --config configs/finetune_2exp.yaml --steps 4
    python benchmarks/train_speed.py --variants configured,cached --quick

Each variant runs ``--steps`` optimisation steps (after one untimed warm-up step) of the
config's network, loss and batch, with its data made the way the variant says:

- ``configured``: as ``hdrnet fit`` does it: a DataLoader with the config's workers renders
  every window on the fly while the main process trains;
- ``cached``: the same windows rendered once beforehand and replayed from memory (what a
  pre-rendered window cache gives; rendering time reported separately);
- ``bf16``: ``configured`` under CPU bf16 autocast;
- ``channels_last``: ``configured`` with the heads in channels-last memory format;
- ``no_fill``: ``configured`` without the unseen fill (its extra flow pass);
- ``one_thread``: ``configured`` with one torch thread;
- ``frozen_flow``: ``cached`` with the flow CNN frozen (as ``HDRVideoModule(frozen=[flow_net])``:
  a fine-tune of the heads to the flows the network makes, whose flows need no autograd graph).

The figures depend on what else runs on the machine: run it alone.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from pathlib import Path

import torch
import yaml
from torch.utils.data import DataLoader, Dataset, default_collate

from hdrnet.data.datamodule import HDRVideoDataModule
from hdrnet.losses import HDRLoss
from hdrnet.models.inputs import Frames
from hdrnet.models.network import HDRNet
from hdrnet.module import freeze_parts

VARIANTS = ("configured", "cached", "bf16", "channels_last", "no_fill", "one_thread",
            "frozen_flow")


class _Replay(Dataset):
    """Pre-rendered windows, replayed."""

    def __init__(self, samples: list[dict]) -> None:
        self.samples = samples

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, i: int) -> dict:
        return self.samples[i]


def load_config(path: Path) -> dict:
    """A config as ``hdrnet fit`` reads it: a ``config:`` key loads its base (relative to the
    file) first, then every dotted key replaces one value."""
    cfg = yaml.safe_load(path.read_text()) or {}
    base_name = cfg.pop("config", None)
    if base_name is None:
        return cfg
    merged = load_config(path.parent / base_name)
    for key, value in cfg.items():
        node = merged
        *parents, leaf = key.split(".")
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    return merged


def _parts(config: Path, batch_size: int | None, crop: int | None
           ) -> tuple[dict, dict, HDRVideoDataModule, float]:
    cfg = load_config(config)
    model = cfg.get("model", {})
    net_args = dict(model.get("net", {}).get("init_args", {}))
    loss_args = dict(model.get("loss", {}).get("init_args", {}))
    data = dict(cfg.get("data", {}))
    if batch_size:
        data["batch_size"] = batch_size
    if crop:
        data["crop_size"] = crop
    net_args["num_exposures"] = len(data.get("exposures", [-2.0, 1.0]))
    lr = float(model.get("optimizer", {}).get("init_args", {}).get("lr", 3e-4))
    return net_args, loss_args, HDRVideoDataModule(**data), lr


def measure(config: Path, variant: str, steps: int, threads: int, batch_size: int | None,
            crop: int | None) -> dict:
    """Run ``steps`` timed training steps of one variant; returns its figures."""
    net_args, loss_args, dm, lr = _parts(config, batch_size, crop)
    torch.set_num_threads(1 if variant == "one_thread" else threads)
    torch.manual_seed(0)
    if variant == "no_fill":
        net_args["unseen_fill"] = False
    net = HDRNet(**net_args).train()
    if variant == "channels_last":
        net.refine.to(memory_format=torch.channels_last)
        net.merge.to(memory_format=torch.channels_last)
    if variant == "frozen_flow":
        freeze_parts(net, ["flow_net"])
    loss = HDRLoss(**loss_args)
    opt = torch.optim.AdamW([p for p in net.parameters() if p.requires_grad], lr=lr)
    dm.train_samples = (steps + 1) * dm.batch_size
    dm.setup("fit")
    render_s = 0.0
    if variant in ("cached", "frozen_flow"):
        t = time.perf_counter()
        samples = [dm.train_set[i] for i in range(len(dm.train_set))]
        render_s = time.perf_counter() - t
        loader = DataLoader(_Replay(samples), batch_size=dm.batch_size, shuffle=True,
                            collate_fn=default_collate)
    else:
        loader = dm.train_dataloader()
    autocast = (torch.autocast("cpu", dtype=torch.bfloat16) if variant == "bf16"
                else contextlib.nullcontext())
    start = None
    losses = []
    for i, batch in enumerate(loader):
        if i == 1:  # the first step (worker start-up, allocations) is not timed
            start = time.perf_counter()
        with autocast:
            out = net(Frames.of(batch), flow_levels=loss.needs_flow_levels)
            terms = loss(out, batch, net)
        opt.zero_grad(set_to_none=True)
        terms["loss"].backward()
        opt.step()
        losses.append(float(terms["loss"].detach()))
    seconds = time.perf_counter() - start
    windows = steps * dm.batch_size
    return {"variant": variant, "windows_per_s": windows / seconds, "s_per_step": seconds / steps,
            "render_s_per_window": render_s / max(len(dm.train_set), 1) if render_s else None,
            "crop": dm.crop_size, "batch": dm.batch_size, "final_loss": losses[-1]}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--config", type=Path, default=Path("configs/train_2exp.yaml"))
    p.add_argument("--variants", default=",".join(VARIANTS))
    p.add_argument("--steps", type=int, default=4, help="timed steps per variant")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--batch-size", type=int, default=None, help="override the config's")
    p.add_argument("--crop", type=int, default=None, help="override the config's crop size")
    p.add_argument("--quick", action="store_true", help="2 steps of batch 2 at 64² (CI)")
    args = p.parse_args(argv)
    if args.quick:
        args.steps, args.batch_size, args.crop = 2, 2, 64
    variants = [v.strip() for v in args.variants.split(",") if v.strip()]
    unknown = sorted(set(variants) - set(VARIANTS))
    if unknown:
        print(f"train_speed: error: unknown variants {unknown}; known: {', '.join(VARIANTS)}",
              file=sys.stderr)
        return 2
    rows = [measure(args.config, v, args.steps, args.threads, args.batch_size, args.crop)
            for v in variants]
    base = rows[0]["windows_per_s"]
    print(f"{args.config}: {args.steps} timed steps per variant, batch {rows[0]['batch']} at "
          f"{rows[0]['crop']}², {args.threads} threads")
    print("| variant | windows/s | s/step | vs first | render s/window (cached) |")
    print("|---|---|---|---|---|")
    for r in rows:
        render = f"{r['render_s_per_window']:.3f}" if r["render_s_per_window"] else ""
        print(f"| {r['variant']} | {r['windows_per_s']:.2f} | {r['s_per_step']:.2f} | "
              f"{r['windows_per_s'] / base:.2f}x | {render} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
