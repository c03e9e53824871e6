"""Evaluation of fitted assets against synthetic ground truth (``rigpapr eval``).

``evaluate(asset, gt_dir, ...) -> EvalReport`` (see ``evaluate.py``); metrics in ``metrics.py``.
"""
from .evaluate import EvalReport, ViewScores, evaluate, load_ground_truth, reference_from_ground_truth  # noqa: F401
from .metrics import chamfer, image_metrics  # noqa: F401
