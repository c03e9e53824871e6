"""Round-trip validation of a folder: each asset read, written to the other format, read back, compared.

For scripts that gate pipelines: a JSON-able report and an exit status (see ``rigpapr validate --roundtrip``)."""

from __future__ import annotations

import tempfile
from pathlib import Path

from .errors import RigPaprError
from .formats import FORMATS, load, save

OTHER = {
    ".usdc": ".glb",
    ".usda": ".glb",
    ".usdz": ".glb",
    ".usd": ".glb",
    ".glb": ".usdc",
    ".gltf": ".usdc",
}

# glTF stores weights renormalized in float32; everything else must come back exactly
WEIGHT_TOL = 2e-7


def roundtrip_file(path, workdir) -> dict:
    """{"path", "ok", "converted", "differences"} or {"path", "ok": False, "error"}: never raises for a
    bad file (except KeyboardInterrupt), so a folder's report always covers every file."""
    path = Path(path)
    item = {"path": str(path), "ok": False}
    try:
        a = load(path)
        out = Path(workdir) / (path.stem + OTHER[path.suffix.lower()])
        item["converted"] = str(out.name)
        save(a, out)
        b = load(out)
        diffs = a.differences(b, weight_tol=WEIGHT_TOL)
        item["differences"] = diffs
        item["ok"] = not diffs
    except RigPaprError as exc:
        item["error"] = str(exc)
    except MemoryError:
        item["error"] = f"{path}: out of memory"
    except Exception as exc:  # noqa: BLE001 -- one bad file never stops the others (a bug, reported as such)
        item["error"] = f"{path}: internal error {type(exc).__name__}: {exc}"
        item["internal"] = True
    return item


def roundtrip_folder(folder) -> dict:
    folder = Path(folder)
    if not folder.is_dir():
        from .errors import InputError

        raise InputError(f"{folder}: not a folder")
    files = sorted(p for p in folder.rglob("*") if p.suffix.lower() in FORMATS and p.is_file())
    with tempfile.TemporaryDirectory() as tmp:
        items = [roundtrip_file(p, tmp) for p in files]
    return {
        "folder": str(folder),
        "assets": items,
        "passed": sum(i["ok"] for i in items),
        "failed": sum(not i["ok"] for i in items),
    }
