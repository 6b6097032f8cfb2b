"""hdrnet: HDR video from alternating-exposure LDR video (multi-exposure CNN flow + merge).

The public API; Lightning parts (``hdrnet.module``, ``hdrnet.data.datamodule``) are imported
only where used, so the network and inference import without Lightning.
"""

__version__ = "0.1.0"

from hdrnet.inference import Reconstructor, load_model, save_weights  # noqa: E402
from hdrnet.io import InputError, LDRSequence, read_exr, read_ldr, write_exr  # noqa: E402
from hdrnet.metrics import psnr_l, psnr_t, ssim_t  # noqa: E402
from hdrnet.models import HDRNet  # noqa: E402
from hdrnet.photometry import (  # noqa: E402
    expose,
    get_response,
    ldr_to_hdr,
    linearize,
    match_exposure,
    merge_exposures,
    mu_law,
    normalize_hdr,
)

__all__ = [
    "__version__",
    "HDRNet",
    "Reconstructor",
    "load_model",
    "save_weights",
    "LDRSequence",
    "InputError",
    "read_exr",
    "write_exr",
    "read_ldr",
    "expose",
    "get_response",
    "linearize",
    "ldr_to_hdr",
    "match_exposure",
    "merge_exposures",
    "mu_law",
    "normalize_hdr",
    "psnr_t",
    "psnr_l",
    "ssim_t",
]
