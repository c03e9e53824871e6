"""The PAPR renderer (U-Net-free proximity attention point rendering).

Public API::

    RendererSettings            settings dataclass, presets "paper", "official", "cpu"
    PAPRRenderer                nn.Module: render_rays / render_camera / render_image,
                                to_state / from_state
    RenderResult, ImageResult   typed outputs
    papr_attention              the differentiable math for a given selection
    select_topk                 exact top-K selection (numba on CPU, torch elsewhere)
    select_topk_bruteforce      its plain-torch oracle
    renderer_from_asset_state   renderer from an asset's RendererState
    load_official_checkpoint    importer for official PAPR U-Net-free checkpoints

Nothing heavy happens at import: numba kernels are compiled (and cached) on first use.
"""

from .settings import PRESETS, RendererSettings
from .select import Selection, select_topk, select_topk_bruteforce, select_topk_numba
from .renderer import (
    ImageResult,
    PAPRRenderer,
    RenderResult,
    papr_attention,
    renderer_from_asset_state,
)
from .official import OfficialCheckpoint, load_official_checkpoint

__all__ = [
    "PRESETS",
    "RendererSettings",
    "Selection",
    "select_topk",
    "select_topk_bruteforce",
    "select_topk_numba",
    "ImageResult",
    "PAPRRenderer",
    "RenderResult",
    "papr_attention",
    "renderer_from_asset_state",
    "OfficialCheckpoint",
    "load_official_checkpoint",
]
