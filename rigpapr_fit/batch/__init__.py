"""Many subjects, many machines (``rigpapr batch``): a TOML manifest of subjects, each run through its stages
(synth, pretrain, rig, fit, export, eval, turntable) on the embedded ``local`` engine (worker processes on this
machine) or on a Ray cluster, with per-subject state, resumption, retries and a summary table.

Public API::

    load_manifest(path) -> Manifest            # checked in full; ManifestError names the entry and field
    run_batch(manifest, out=None, engine="local", workers=, threads=, retries=, ray_address=) -> BatchResult

docs/batch.md describes the manifest, the folders and the engines.
"""

from .manifest import (
    STAGES,
    Manifest,
    ManifestError,
    Resources,
    Subject,
    load_manifest,
    parse_manifest,
)
from .report import SubjectRow
from .runner import BatchResult, run_batch

__all__ = [
    "STAGES",
    "Manifest",
    "ManifestError",
    "Resources",
    "Subject",
    "load_manifest",
    "parse_manifest",
    "SubjectRow",
    "BatchResult",
    "run_batch",
]
