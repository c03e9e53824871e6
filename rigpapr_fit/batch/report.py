"""The batch's summary table: one row per subject (the paper's columns: PSNR / SSIM / LPIPS at the training view
and the novel views, Chamfer; plus time and peak memory), with the means over the subjects that have each
figure, written as Markdown, CSV and JSON."""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import asdict, dataclass, fields
from pathlib import Path

from rigpapr_io.atomic import atomic_write_text

from .state import read_state

__all__ = ["SubjectRow", "subject_row", "write_summary", "METRICS"]

METRICS = (
    "train_psnr",
    "train_ssim",
    "train_lpips",
    "novel_psnr",
    "novel_ssim",
    "novel_lpips",
    "chamfer",
    "seconds",
    "peak_rss_gib",
)


@dataclass
class SubjectRow:
    """One subject's line of the summary. status: "done", "failed", "interrupted" or "pending"; the metrics
    are None where the stage that measures them did not run (train_* come from ``eval``, else from the fit's own
    final metrics; novel_* and chamfer only from ``eval``); seconds: the sum of its stages' wall times (over
    every run that made them); peak_rss_gib: the largest peak resident memory of its stages' tasks (GiB);
    ran: the stages this run executed; skipped: those already done; error: the first failure."""

    subject: str
    status: str
    train_psnr: float | None = None
    train_ssim: float | None = None
    train_lpips: float | None = None
    novel_psnr: float | None = None
    novel_ssim: float | None = None
    novel_lpips: float | None = None
    chamfer: float | None = None
    seconds: float | None = None
    peak_rss_gib: float | None = None
    stages: str = ""
    ran: str = ""
    skipped: str = ""
    attempts: int = 0
    error: str | None = None


def _read_json(p: Path):
    try:
        return json.loads(p.read_text())
    except (OSError, ValueError):
        return None


def _num(v):
    return (
        float(v)
        if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
        else None
    )


def subject_row(
    name: str, folder: Path, status: str, stages, ran=(), skipped=(), attempts=0, error=None
) -> SubjectRow:
    row = SubjectRow(
        name,
        status,
        stages=" ".join(stages),
        ran=" ".join(ran),
        skipped=" ".join(skipped),
        attempts=attempts,
        error=error,
    )
    st = read_state(folder)
    done = {k: v for k, v in st.stages.items() if k in stages}
    if done:
        row.seconds = sum(r.seconds for r in done.values())
        row.peak_rss_gib = max(r.peak_rss for r in done.values()) / 2**30
    ev = _read_json(folder / "eval" / "metrics.json") if "eval" in done else None
    if ev:
        for r in ev.get("summary", []):
            pre = "train" if r.get("set") == "training view" else "novel"
            for m in ("psnr", "ssim", "lpips"):
                setattr(row, f"{pre}_{m}", _num(r.get(m)))
        row.chamfer = _num(ev.get("chamfer_mean"))
    elif "fit" in done:
        fm = _read_json(folder / "fit" / "metrics.json") or {}
        final = fm.get("final", {})
        row.train_psnr, row.train_ssim = _num(final.get("psnr_mean")), _num(final.get("ssim_mean"))
    return row


def _mean(rows, k):
    vals = [getattr(r, k) for r in rows if getattr(r, k) is not None]
    return sum(vals) / len(vals) if vals else None


def _fmt(v, spec):
    return "—" if v is None else format(v, spec)


_SPECS = {
    "train_psnr": ".2f",
    "train_ssim": ".4f",
    "train_lpips": ".3f",
    "novel_psnr": ".2f",
    "novel_ssim": ".4f",
    "novel_lpips": ".3f",
    "chamfer": ".3e",
    "seconds": ".1f",
    "peak_rss_gib": ".2f",
}
_HEAD = {
    "train_psnr": "train PSNR ↑",
    "train_ssim": "train SSIM ↑",
    "train_lpips": "train LPIPS ↓",
    "novel_psnr": "novel PSNR ↑",
    "novel_ssim": "novel SSIM ↑",
    "novel_lpips": "novel LPIPS ↓",
    "chamfer": "Chamfer ↓",
    "seconds": "time (s)",
    "peak_rss_gib": "peak mem (GiB)",
}


def to_markdown(rows: list, title: str) -> str:
    means = {k: _mean(rows, k) for k in METRICS}
    out = [
        f"# {title}",
        "",
        f"{sum(r.status == 'done' for r in rows)} of {len(rows)} subjects done; "
        "training view = the driving camera, novel views = the ground truth's other cameras (mean over cameras "
        "and frames); Chamfer as in `rigpapr eval`; time = the sum of the subject's stage wall times; "
        "— = not measured (no eval stage, or LPIPS absent).",
        "",
        "| subject | status | " + " | ".join(_HEAD[k] for k in METRICS) + " | error |",
        "|---|---|" + "---|" * len(METRICS) + "---|",
    ]
    for r in rows:
        err = (r.error or "").replace("|", "\\|")
        out.append(
            f"| {r.subject} | {r.status} | "
            + " | ".join(_fmt(getattr(r, k), _SPECS[k]) for k in METRICS)
            + f" | {err} |"
        )
    out.append("| **mean** | | " + " | ".join(_fmt(means[k], _SPECS[k]) for k in METRICS) + " | |")
    return "\n".join(out) + "\n"


def to_csv(rows: list) -> str:
    buf = io.StringIO()
    names = [f.name for f in fields(SubjectRow)]
    w = csv.writer(buf)
    w.writerow(names)
    for r in rows:
        w.writerow(["" if getattr(r, n) is None else getattr(r, n) for n in names])
    means = {k: _mean(rows, k) for k in METRICS}
    w.writerow(
        ["mean", ""] + ["" if n not in METRICS or means[n] is None else means[n] for n in names[2:]]
    )
    return buf.getvalue()


def write_summary(out: Path, rows: list, extra: dict) -> dict:
    """summary.md, summary.csv and summary.json in ``out``; returns their paths."""
    out = Path(out)
    paths = {"md": out / "summary.md", "csv": out / "summary.csv", "json": out / "summary.json"}
    atomic_write_text(paths["md"], to_markdown(rows, "Batch summary"))
    atomic_write_text(paths["csv"], to_csv(rows))
    atomic_write_text(
        paths["json"],
        json.dumps(
            {
                **extra,
                "subjects": [asdict(r) for r in rows],
                "mean": {k: _mean(rows, k) for k in METRICS},
            },
            indent=2,
        ),
    )
    return paths
