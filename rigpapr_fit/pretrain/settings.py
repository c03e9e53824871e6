"""Settings of static PAPR training: one dataclass, a docstring per field, named presets."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, replace

from rigpapr_io.errors import InputError

__all__ = ["PretrainSettings", "PRESETS"]


@dataclass
class PretrainSettings:
    """How a static PAPR cloud is trained from NeRF-synthetic data.

    Learning rates of positions are in *network units* (world x ``coord_scale``), as in the
    official recipe; the trainer divides them by ``coord_scale`` for the world-unit parameters.
    """

    # ------------------------------------------------------------------ renderer
    renderer_preset: str = "cpu"
    """Name of the ``RendererSettings`` preset the networks start from ("cpu", "paper", "official")."""

    renderer_overrides: dict = field(default_factory=dict)
    """Renderer settings replacing the preset's (e.g. ``{"K": 12}``); ``coord_scale`` is set from the data."""

    subject_extent: float = 20.0
    """The subject's largest bounding-box side (of the carved hull) in network units; sets
    ``coord_scale = subject_extent / hull side`` (official: objects of ~2 units x 10)."""

    # ------------------------------------------------------------------ data
    downscale: int = 1
    """Integer factor the training and test images are box-downscaled by."""

    max_train_views: int | None = None
    """Use at most this many training views (evenly spaced), None = all."""

    max_test_views: int | None = 8
    """Evaluate the held-out PSNR on at most this many test views (evenly spaced), None = all."""

    # ------------------------------------------------------------------ initialization
    num_points: int = 4000
    """Number of points carved onto the visual hull's surface at the start."""

    carve_resolution: int = 96
    """Voxels along the longest side of the subject's box for the fine visual-hull carve."""

    feature_init_std: float = 0.1
    """Features start as N(0, std^2) (official: N(0, 1))."""

    tau_init: float = 0.0
    """Initial influence score of every point (official: 0)."""

    # ------------------------------------------------------------------ optimisation
    iters: int = 3000
    """Number of optimisation steps."""

    patch_size: int = 32
    """Side of the square image patches sampled each step (official: one 160 x 160 patch)."""

    patches_per_step: int = 2
    """Patches per step, each from a random training view."""

    foreground_patch_fraction: float = 0.8
    """Probability that a patch is centred on a random foreground (mask) pixel rather than anywhere."""

    l1_weight: float = 0.0
    """Weight of the L1 photometric term."""

    mse_weight: float = 1.0
    """Weight of the MSE photometric term (official: 1)."""

    ssim_weight: float = 0.2
    """Weight of the (1 - SSIM) term on patches (0 disables SSIM)."""

    lpips_weight: float = 0.0
    """Weight of LPIPS(VGG) (official 0.01). Used only if LPIPS with local weights is available;
    otherwise the run records LPIPS as absent (no substitute)."""

    lr_points: float = 2e-3
    """Adam learning rate of point positions in network units (official 2e-3, cosine to 0)."""

    lr_features: float = 1e-3
    """Adam learning rate of point features (official 1e-3)."""

    lr_tau: float = 1e-3
    """Adam learning rate of influence scores (official 1e-3)."""

    lr_networks: float = 3e-4
    """Adam learning rate of the key/query/value networks (official 3e-4)."""

    warmup_networks: int = 10_000
    """Linear warm-up steps of the network learning rate (official 10k)."""

    lr_final_ratio: float = 0.0
    """Every learning rate follows a cosine from its value to ``value * lr_final_ratio`` at ``iters``."""

    # ------------------------------------------------------------------ pruning / growing
    prune_every: int = 500
    """Prune every this many steps (0 = never)."""

    prune_start: int = 10_000
    """First step at which pruning may happen."""

    prune_end: int = 150_000
    """Last step at which pruning may happen."""

    prune_tau_threshold: float = 0.0
    """Points with tau <= this are removed, and so are points no ray selected since the last prune."""

    grow_every: int = 1000
    """Grow every this many steps (0 = never)."""

    grow_start: int = 20_000
    """First step at which growing may happen."""

    grow_end: int = 70_000
    """Last step at which growing may happen."""

    grow_count: int = 500
    """Points added per growing step: that many points with the most varying 10-NN distances each
    spawn one random convex combination of their 3 nearest neighbours (self included)."""

    grow_knn: int = 10
    """Neighbours whose distance spread (standard deviation) ranks points for growing."""

    max_points: int = 30_000
    """Growing stops at this many points."""

    # ------------------------------------------------------------------ bookkeeping
    checkpoint_every: int = 500
    """Write an (atomic) checkpoint beside the output every this many steps (0 = only at the end)."""

    eval_every: int = 0
    """Measure the held-out PSNR every this many steps (0 = only at the end)."""

    render_batch_rays: int = 8192
    """Rays per renderer call when rendering whole images (evaluation, previews)."""

    torch_threads: int = 0
    """Torch intra-op threads during training (0 = torch's default). On a CPU shared with other
    jobs, 1 thread can be several times faster than 2 (OpenMP barriers spin when oversubscribed)."""

    seed: int = 0
    """Seed of every random choice (initialization, networks, patches, growing)."""

    # ------------------------------------------------------------------ API
    @classmethod
    def preset(cls, name: str, **overrides) -> "PretrainSettings":
        """Named presets: ``"quick"`` (2-core CPU, minutes), ``"paper"`` (published recipe on a GPU),
        ``"tiny"`` (seconds; tests and smoke runs). ``overrides`` replace fields."""
        if name not in PRESETS:
            raise InputError(f"pretrain preset: unknown {name!r}; known: {', '.join(PRESETS)}")
        s = cls(**PRESETS[name])
        s = replace(s, **overrides) if overrides else s
        s.validate()
        return s

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "PretrainSettings":
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise InputError(f"pretrain settings: unknown field {unknown[0]!r}")
        s = cls(**d)
        s.validate()
        return s

    def validate(self) -> None:
        """Raise InputError naming the first invalid field."""

        def bad(name, msg):
            raise InputError(f"pretrain settings.{name}: {msg}")

        for n in (
            "num_points",
            "carve_resolution",
            "iters",
            "patch_size",
            "patches_per_step",
            "max_points",
            "grow_knn",
            "render_batch_rays",
            "downscale",
        ):
            v = getattr(self, n)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                bad(n, f"expected an integer >= 1, got {v!r}")
        for n in (
            "prune_every",
            "prune_start",
            "prune_end",
            "grow_every",
            "grow_start",
            "grow_end",
            "grow_count",
            "checkpoint_every",
            "eval_every",
            "warmup_networks",
            "seed",
            "torch_threads",
        ):
            v = getattr(self, n)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                bad(n, f"expected an integer >= 0, got {v!r}")
        for n in (
            "subject_extent",
            "feature_init_std",
            "tau_init",
            "l1_weight",
            "mse_weight",
            "ssim_weight",
            "lpips_weight",
            "lr_points",
            "lr_features",
            "lr_tau",
            "lr_networks",
            "lr_final_ratio",
            "foreground_patch_fraction",
            "prune_tau_threshold",
        ):
            v = getattr(self, n)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                bad(n, f"expected a finite number, got {v!r}")
        for n in (
            "l1_weight",
            "mse_weight",
            "ssim_weight",
            "lpips_weight",
            "lr_points",
            "lr_features",
            "lr_tau",
            "lr_networks",
            "lr_final_ratio",
            "feature_init_std",
        ):
            if getattr(self, n) < 0:
                bad(n, f"must be >= 0, got {getattr(self, n)}")
        if self.subject_extent <= 0:
            bad("subject_extent", "must be > 0")
        if not 0 <= self.foreground_patch_fraction <= 1:
            bad("foreground_patch_fraction", "must lie in [0, 1]")
        if self.l1_weight + self.mse_weight + self.ssim_weight <= 0:
            bad("mse_weight", "at least one of l1/mse/ssim weights must be > 0")
        if self.ssim_weight > 0 and self.patch_size < 11:
            bad("patch_size", f"SSIM needs patches of at least 11 x 11, got {self.patch_size}")
        if self.num_points > self.max_points:
            bad("num_points", f"{self.num_points} exceeds max_points {self.max_points}")
        if not isinstance(self.renderer_overrides, dict):
            bad("renderer_overrides", "expected a dict")
        for k in ("max_train_views", "max_test_views"):
            v = getattr(self, k)
            if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < 1):
                bad(k, f"expected None or an integer >= 1, got {v!r}")


PRESETS: dict[str, dict] = {
    # The published recipe (GPU): 250k steps, one 160x160 patch, MSE (+0.01 LPIPS if present),
    # official learning rates and pruning/growing schedules, official networks.
    "paper": dict(
        renderer_preset="paper",
        num_points=10_000,
        carve_resolution=128,
        feature_init_std=1.0,
        tau_init=0.0,
        iters=250_000,
        patch_size=160,
        patches_per_step=1,
        foreground_patch_fraction=0.0,
        l1_weight=0.0,
        mse_weight=1.0,
        ssim_weight=0.0,
        lpips_weight=0.01,
        lr_points=2e-3,
        lr_features=1e-3,
        lr_tau=1e-3,
        lr_networks=3e-4,
        warmup_networks=10_000,
        lr_final_ratio=0.0,
        prune_every=500,
        prune_start=10_000,
        prune_end=150_000,
        grow_every=1000,
        grow_start=20_000,
        grow_end=70_000,
        grow_count=500,
        max_points=30_000,
        checkpoint_every=5000,
        eval_every=10_000,
        render_batch_rays=16384,
        max_test_views=None,
    ),
    # A 2-core CPU in minutes: small networks, a carved surface start, larger learning rates
    # for the few thousand steps, short schedules.
    "quick": dict(
        renderer_preset="cpu",
        renderer_overrides={"K": 12},
        num_points=4000,
        carve_resolution=96,
        feature_init_std=0.1,
        tau_init=0.0,
        iters=3000,
        patch_size=32,
        patches_per_step=2,
        foreground_patch_fraction=0.8,
        l1_weight=0.0,
        mse_weight=1.0,
        ssim_weight=0.2,
        lpips_weight=0.0,
        lr_points=2e-3,
        lr_features=1e-2,
        lr_tau=1e-2,
        lr_networks=2e-3,
        warmup_networks=100,
        lr_final_ratio=0.05,
        prune_every=250,
        prune_start=500,
        prune_end=2500,
        grow_every=250,
        grow_start=750,
        grow_end=2000,
        grow_count=200,
        max_points=8000,
        checkpoint_every=500,
        eval_every=0,
        render_batch_rays=8192,
        max_test_views=8,
    ),
    # Seconds: unit tests and smoke runs on tiny images.
    "tiny": dict(
        renderer_preset="cpu",
        renderer_overrides={"K": 8, "feature_dim": 8},
        num_points=600,
        carve_resolution=40,
        feature_init_std=0.1,
        tau_init=0.0,
        iters=60,
        patch_size=16,
        patches_per_step=2,
        foreground_patch_fraction=0.8,
        ssim_weight=0.2,
        lr_points=2e-3,
        lr_features=1e-2,
        lr_tau=1e-2,
        lr_networks=2e-3,
        warmup_networks=10,
        lr_final_ratio=0.1,
        prune_every=20,
        prune_start=20,
        prune_end=50,
        grow_every=20,
        grow_start=20,
        grow_end=50,
        grow_count=50,
        max_points=2000,
        checkpoint_every=0,
        render_batch_rays=4096,
        max_test_views=2,
        torch_threads=1,
    ),
}
