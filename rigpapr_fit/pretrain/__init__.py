"""Static PAPR training (``rigpapr pretrain``): carve, train, prune/grow, checkpoint, evaluate, save."""

from .cloud_npz import load_cloud_npz, save_cloud_npz  # noqa: F401
from .init import carve_visual_hull, initial_cloud, sample_surface_points, scene_box, surface_voxels  # noqa: F401
from .settings import PRESETS, PretrainSettings  # noqa: F401

__all__ = [
    "PretrainSettings",
    "PRESETS",
    "pretrain",
    "PretrainTrainer",
    "PretrainResult",
    "save_cloud_npz",
    "load_cloud_npz",
    "initial_cloud",
    "carve_visual_hull",
    "surface_voxels",
    "sample_surface_points",
    "scene_box",
]


def __getattr__(name):  # the trainer and pipeline import the renderer: load them when used
    if name in ("pretrain", "PretrainResult"):
        from . import pipeline

        return getattr(pipeline, name)
    if name == "PretrainTrainer":
        from .trainer import PretrainTrainer

        return PretrainTrainer
    raise AttributeError(name)
