"""Network modules, one per box of the seed's diagram, wired together in :mod:`network`."""

from hdrnet.models.correlation import Correlation, correlation
from hdrnet.models.flow_net import MultiExposureFlowNet
from hdrnet.models.heads import MergeHead, RefineHead
from hdrnet.models.inputs import Ablation, Flows, Frames, Scales
from hdrnet.models.network import HDRNet
from hdrnet.models.occlusion import fill_occlusions, occlusion_mask
from hdrnet.models.warp import backward_warp, resize_flow

__all__ = [
    "Correlation",
    "correlation",
    "MultiExposureFlowNet",
    "MergeHead",
    "RefineHead",
    "HDRNet",
    "Frames",
    "Flows",
    "Scales",
    "Ablation",
    "fill_occlusions",
    "occlusion_mask",
    "backward_warp",
    "resize_flow",
]
