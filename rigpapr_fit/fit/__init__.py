"""The motion fit (issue 5): Phase 1 (per-frame rotations + root translation, depth prior) and
Phase 2 (temporal correction MLP + skinning-weight refinement, track prior), renderer frozen.

Public API::

    fit(cloud_asset, rig_asset | None, video: VideoInputs, settings, out_dir, resume=False) -> FitResult
    FitSettings, Phase1Settings, Phase2Settings, PRESETS ("quick", "paper"), ablation(settings, name)
    VideoInputs, load_video_inputs(video, camera, masks=, depth=, tracks=), validate_inputs(...)
    TorchRig (the differentiable rig), terms (loss functions)

Submodules are light to import; torch-heavy work happens only when ``fit`` runs.
"""

from .settings import ABLATIONS, PRESETS, FitSettings, Phase1Settings, Phase2Settings, ablation
from .inputs import VideoInputs, load_video_inputs, validate_inputs
from .model import TorchRig
from .api import FitResult, fit

__all__ = [
    "ABLATIONS",
    "PRESETS",
    "FitSettings",
    "Phase1Settings",
    "Phase2Settings",
    "ablation",
    "VideoInputs",
    "load_video_inputs",
    "validate_inputs",
    "TorchRig",
    "FitResult",
    "fit",
]
