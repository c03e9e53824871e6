"""Auto-rig a static point cloud: a transient voxel-closing proxy, a curve skeleton turned into a
rooted joint tree, bone-heat skinning weights, and bring-your-own rigs (RigNet text, glTF, USD).

Classical, offline stand-ins for the paper's learned OffsetOPT + Puppeteer (see
benchmarks/rig_results.md for what was measured)."""

from .autorig import METHOD, RigResult, autorig, rig_asset, skin_skeleton
from .metrics import score_skeleton, score_skinning
from .proxy import Proxy, build_proxy, check_points
from .rigfile import FileRig, read_rig_file, read_rignet, transfer_rig, write_rignet
from .settings import PRESETS, RigSettings, preset
from .skeleton import SkeletonTree, extract_skeleton
from .weights import idw_transfer

__all__ = [
    "METHOD",
    "RigResult",
    "autorig",
    "rig_asset",
    "skin_skeleton",
    "score_skeleton",
    "score_skinning",
    "Proxy",
    "build_proxy",
    "check_points",
    "FileRig",
    "read_rig_file",
    "read_rignet",
    "transfer_rig",
    "write_rignet",
    "PRESETS",
    "RigSettings",
    "preset",
    "SkeletonTree",
    "extract_skeleton",
    "idw_transfer",
]
