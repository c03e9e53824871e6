"""The batch manifest: a TOML file listing subjects, checked in full before any work.

``load_manifest(path) -> Manifest`` parses the TOML, checks it against
``schemas/batch_manifest.schema.json``, then checks what a schema cannot: that every path exists,
that the stages a subject asks for have their inputs, and that every preset and ``--set`` override
builds valid settings for its stage. Every error is a :class:`ManifestError` naming the manifest,
the subject entry (index and name) and the field.
"""

from __future__ import annotations

import dataclasses
import json
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from rigpapr_io.errors import InputError

__all__ = [
    "STAGES",
    "ManifestError",
    "Manifest",
    "Subject",
    "Resources",
    "load_manifest",
    "parse_manifest",
    "stage_settings",
]

STAGES = ("synth", "pretrain", "rig", "fit", "export", "eval", "turntable")
"""Every stage, in the order they run within a subject."""

SCHEMA = "batch_manifest.schema.json"
DEFAULT_RETRIES = 2
DEFAULT_THREADS = 1
DEFAULT_PRESETS = {"synth": "quick", "pretrain": "quick", "rig": "default", "fit": "quick"}
DEFAULT_FORMATS = ("usdc", "glb")


class ManifestError(InputError):
    """A manifest that cannot run: ``entry`` (e.g. ``subject[1] 'bird'``, or ``batch``) and ``field``."""

    def __init__(self, path, entry: str, field_name: str, message: str):
        self.path, self.entry, self.field = str(path), entry, field_name
        super().__init__(f"{path}: {entry}: {field_name}: {message}")


@dataclass(frozen=True)
class Resources:
    """What one task of a stage asks the engine for: CPUs and GPUs (fractions allowed on Ray)."""

    num_cpus: float = 1.0
    num_gpus: float = 0.0


@dataclass(frozen=True)
class Subject:
    """One subject of a batch, paths resolved against the manifest's folder.

    name: its folder under the batch output; index: its position in the manifest; the inputs (absolute
    path strings or None); stages: the stages to run, in pipeline order; options: per-stage options
    (``{"fit": {"preset": "quick", "set": [...]}, "eval": {"max_novel": 1}, ...}``)."""

    name: str
    index: int
    source: str | None = None
    static: str | None = None
    cloud: str | None = None
    rig: str | None = None
    video: str | None = None
    camera: str | None = None
    masks: str | None = None
    depth: str | None = None
    tracks: str | None = None
    gt: str | None = None
    stages: tuple = ()
    options: dict = field(default_factory=dict, hash=False, compare=False)

    @property
    def entry(self) -> str:
        return f"subject[{self.index}] '{self.name}'"

    def option(self, stage: str, key: str, default=None):
        return self.options.get(stage, {}).get(key, default)


@dataclass(frozen=True)
class Manifest:
    """A checked manifest: ``path``, the output folder ``out`` (absolute, may be None: then the CLI's
    ``--out`` is required), worker-death ``retries``, torch ``threads`` per worker, per-stage
    ``resources`` and the ``subjects``."""

    path: str
    out: str | None
    retries: int
    threads: int
    resources: dict
    subjects: tuple

    def resources_for(self, stage: str) -> Resources:
        return self.resources.get(stage, Resources())


def load_manifest(path) -> Manifest:
    """Read and check a TOML manifest (see the module docstring); raises ManifestError."""
    path = Path(path)
    if not path.is_file():
        raise ManifestError(
            path, "manifest", "path", "not a file" if path.exists() else "file does not exist"
        )
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ManifestError(path, "manifest", "syntax", f"not valid TOML ({exc})") from None
    return parse_manifest(data, path)


def _entry_of(data: dict, where: list) -> tuple[str, list]:
    if len(where) >= 2 and where[0] == "subject" and isinstance(where[1], int):
        subs = data.get("subject") or []
        name = (
            subs[where[1]].get("name")
            if where[1] < len(subs) and isinstance(subs[where[1]], dict)
            else None
        )
        return (f"subject[{where[1]}]" + (f" '{name}'" if isinstance(name, str) else "")), where[2:]
    if where:
        return str(where[0]), where[1:]
    return "manifest", []


def _schema_check(data: dict, path: Path) -> None:
    import jsonschema

    from rigpapr_io.camera import schema_path

    schema = json.loads(schema_path(SCHEMA).read_text())
    errors = sorted(
        jsonschema.Draft202012Validator(schema).iter_errors(data),
        key=lambda e: [str(p) for p in e.absolute_path],
    )
    if not errors:
        return
    e = errors[0]
    where = list(e.absolute_path)
    entry, rest = _entry_of(data, where)
    msg = e.message
    if e.validator == "additionalProperties":
        extra = sorted(set(e.instance) - set(e.schema.get("properties", {})))
        rest = rest + [extra[0]] if extra else rest
        known = ", ".join(sorted(e.schema.get("properties", {})))
        msg = f"unknown field (known here: {known})"
    elif e.validator == "required":
        missing = [r for r in e.validator_value if r not in e.instance]
        rest = rest + missing[:1]
        msg = "required field is missing"
    fld = (
        ".".join(str(p) if not isinstance(p, int) else f"[{p}]" for p in rest).replace(".[", "[")
        or "(entry)"
    )
    raise ManifestError(path, entry, fld, msg)


def _merge_options(defaults: dict, own: dict) -> dict:
    out = {}
    for stage in set(defaults) | set(own):
        d, o = dict(defaults.get(stage, {})), own.get(stage, {})
        merged = {**d, **o}
        if "set" in d or "set" in o:
            merged["set"] = list(d.get("set", [])) + list(o.get("set", []))
        out[stage] = merged
    return out


def parse_manifest(data: dict, path="<manifest>") -> Manifest:
    """Check a parsed manifest (a dict as TOML gives it); ``path`` names it in errors and anchors relative paths."""
    path = Path(path)
    _schema_check(data, path)
    base = path.resolve().parent if path.suffix else Path.cwd()
    batch = data.get("batch", {})
    defaults = data.get("defaults", {})
    out = str((base / batch["out"]).resolve()) if "out" in batch else None
    resources = {
        st: Resources(**{k: float(v) for k, v in r.items()})
        for st, r in batch.get("resources", {}).items()
    }
    subjects, seen = [], {}
    for i, raw in enumerate(data["subject"]):
        entry = f"subject[{i}] '{raw['name']}'"
        if raw["name"].lower() in seen:
            raise ManifestError(
                path,
                entry,
                "name",
                f"duplicate of subject[{seen[raw['name'].lower()]}] "
                "(names are folders: unique, case-insensitively)",
            )
        seen[raw["name"].lower()] = i
        paths = {}
        for key in (
            "source",
            "static",
            "cloud",
            "rig",
            "video",
            "camera",
            "masks",
            "depth",
            "tracks",
            "gt",
        ):
            if key in raw:
                p = (base / raw[key]).resolve()
                if not p.exists():
                    raise ManifestError(path, entry, key, f"{p} does not exist")
                paths[key] = str(p)
        options = _merge_options(defaults.get("options", {}), raw.get("options", {}))
        stages = _plan_stages(path, entry, paths, raw.get("stages") or defaults.get("stages"))
        subj = Subject(raw["name"], i, stages=stages, options=options, **paths)
        for (
            stage
        ) in stages:  # build each stage's settings once: a bad preset or --set is refused here
            try:
                stage_settings(subj, stage)
            except ManifestError:
                raise
            except InputError as exc:
                raise ManifestError(path, entry, f"options.{stage}", str(exc)) from None
        subjects.append(subj)
    return Manifest(
        str(path),
        out,
        int(batch.get("retries", DEFAULT_RETRIES)),
        int(batch.get("threads", DEFAULT_THREADS)),
        resources,
        tuple(subjects),
    )


def _plan_stages(path, entry: str, paths: dict, asked) -> tuple:
    starts = [k for k in ("source", "static", "cloud") if k in paths]
    if len(starts) != 1:
        raise ManifestError(
            path,
            entry,
            "source/static/cloud",
            "give exactly one of 'source' (a skinned glTF to synth), 'static' (a NeRF-synthetic "
            f"folder to pretrain) or 'cloud' (a ready cloud); got {starts or 'none'}",
        )
    start = starts[0]
    if start == "source":
        for k in ("video", "camera", "masks", "depth", "gt"):
            if k in paths:
                raise ManifestError(
                    path, entry, k, "not allowed with 'source': the synth stage renders it"
                )
        if Path(paths["source"]).suffix.lower() not in (".glb", ".gltf"):
            raise ManifestError(path, entry, "source", "expected a skinned glTF (.glb/.gltf)")
    else:
        for k in ("video", "camera"):
            if k not in paths:
                raise ManifestError(
                    path, entry, k, f"required for a subject that starts from '{start}'"
                )
    if start == "static" and not (Path(paths["static"]) / "transforms_train.json").is_file():
        raise ManifestError(
            path,
            entry,
            "static",
            f"{paths['static']} has no transforms_train.json (expected a NeRF-synthetic folder)",
        )
    for k in ("cloud", "rig"):
        if k in paths and Path(paths[k]).suffix.lower() not in (
            ".usdc",
            ".usda",
            ".usdz",
            ".usd",
            ".glb",
            ".gltf",
        ):
            raise ManifestError(
                path, entry, k, "expected an asset file (.usdc/.usda/.usdz/.usd/.glb/.gltf)"
            )
    has_gt = start == "source" or "gt" in paths
    if asked is None:
        asked = [
            s
            for s in STAGES
            if not (s == "synth" and start != "source")
            and not (s == "pretrain" and start == "cloud")
            and not (s == "rig" and "rig" in paths)
            and not (s == "eval" and not has_gt)
        ]
    stages = tuple(s for s in STAGES if s in asked)
    need = {"synth": start == "source", "pretrain": start in ("source", "static")}
    for s in ("synth", "pretrain"):
        if s in stages and not need[s]:
            raise ManifestError(
                path,
                entry,
                "stages",
                f"'{s}' needs a subject that starts from "
                f"{'source' if s == 'synth' else 'source or static'}",
            )
        if need[s] and s not in stages and any(t in stages for t in STAGES[STAGES.index(s) + 1 :]):
            raise ManifestError(
                path,
                entry,
                "stages",
                f"'{s}' is missing: this subject's later stages need its output",
            )
    if "rig" in stages and "rig" in paths:
        raise ManifestError(
            path, entry, "stages", "'rig' with a given 'rig' file: drop one of them"
        )
    for s in ("export", "eval", "turntable"):
        if s in stages and "fit" not in stages:
            raise ManifestError(path, entry, "stages", f"'{s}' needs 'fit'")
    if "eval" in stages and not has_gt:
        raise ManifestError(
            path, entry, "stages", "'eval' needs 'gt' (a rigpapr synth folder) or a 'source'"
        )
    return stages


def _parse_set(items, where: str) -> dict:
    out = {}
    for kv in items:
        key, _, val = kv.partition("=")
        try:
            out[key] = json.loads(val)
        except json.JSONDecodeError as exc:
            raise InputError(
                f"set {kv}: the value is not JSON ({exc}); strings need quotes"
            ) from None
    return out


def _dataclass_overrides(cls, items, where: str, forbidden=()) -> dict:
    over = _parse_set(items, where)
    names = {f.name for f in dataclasses.fields(cls)}
    for k in over:
        if k not in names or k in forbidden:
            raise InputError(
                f"set {k}: unknown {where} setting (known: {', '.join(sorted(names - set(forbidden)))})"
            )
    return over


def stage_settings(subject: Subject, stage: str):
    """The settings object a stage runs with (SynthSettings, PretrainSettings, RigSettings, FitSettings), or None
    for the stages without one; raises InputError on a bad preset or override."""
    opts = subject.options.get(stage, {})
    preset = opts.get("preset", DEFAULT_PRESETS.get(stage))
    items = opts.get("set", [])
    if stage == "synth":
        from rigpapr_fit.synth import SynthSettings

        over = _dataclass_overrides(
            SynthSettings, items, "synth", forbidden=("source", "overwrite", "progress")
        )
        for k, v in over.items():  # TOML/JSON have no tuples
            if isinstance(v, list):
                over[k] = tuple(v)
        s = SynthSettings.from_preset(
            preset, source=subject.source, overwrite=True, progress=False, **over
        )
        s.validate()
        return s
    if stage == "pretrain":
        from rigpapr_fit.pretrain import PretrainSettings

        return PretrainSettings.preset(
            preset, **_dataclass_overrides(PretrainSettings, items, "pretrain")
        )
    if stage == "rig":
        from rigpapr_fit.rig import RigSettings, preset as rig_preset

        over = _dataclass_overrides(RigSettings, items, "rig")
        s = rig_preset(preset)
        try:
            return s.replace(**over) if over else s
        except (TypeError, ValueError) as exc:
            raise InputError(f"rig settings: {exc}") from None
    if stage == "fit":
        from rigpapr_fit.fit import FitSettings

        s = FitSettings.preset_named(preset)
        return s.with_overrides(items, where="set") if items else s
    if "preset" in opts or "set" in opts:
        raise InputError(f"the {stage} stage takes no preset or set")
    return None
