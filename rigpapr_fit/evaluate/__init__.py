"""Evaluation of fitted assets against synthetic ground truth (``rigpapr eval``).

``evaluate(asset, gt_dir, ...) -> EvalReport`` (see ``evaluate.py``); metrics in ``metrics.py``.
"""

from .evaluate import (
    EvalReport,
    ViewScores,
    evaluate,
    load_ground_truth,
    reference_from_ground_truth,
)
from .metrics import chamfer, image_metrics

__all__ = [
    "EvalReport",
    "ViewScores",
    "evaluate",
    "load_ground_truth",
    "reference_from_ground_truth",
    "chamfer",
    "image_metrics",
]
