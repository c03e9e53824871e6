"""``rigpapr validate FILE`` and ``rigpapr validate --roundtrip DIR``.

Exit status 0 only when every check holds; each problem is printed with where it is."""

from __future__ import annotations

import json
import sys
from pathlib import Path


def add_arguments(p):
    p.add_argument("path", help="an asset file, or with --roundtrip a folder of assets")
    p.add_argument(
        "--roundtrip",
        action="store_true",
        help="for every asset in the folder: read, write to the other format, read back, compare",
    )
    p.add_argument(
        "--json", metavar="FILE", help="also write the report as JSON to FILE ('-' for stdout)"
    )
    p.add_argument(
        "--require-official",
        action="store_true",
        help="INVALID (exit 1) when the format's official validator (the Khronos glTF validator, "
        "UsdValidation) did not run; without it that is a WARNING",
    )


def run(args) -> int:
    if args.roundtrip:
        from rigpapr_io.roundtrip import roundtrip_folder

        report = roundtrip_folder(args.path)
        for item in report["assets"]:
            status = "ok" if item["ok"] else "FAIL"
            print(f"{status:4s} {item['path']} -> {item.get('converted', '?')}")
            for d in item.get("differences", []):
                print(f"       {d}")
            if item.get("error"):
                print(f"       error: {item['error']}")
        print(f"{report['passed']} passed, {report['failed']} failed")
        _dump(args.json, report)
        return 0 if report["failed"] == 0 and report["passed"] > 0 else 1

    from rigpapr_io.formats import validate

    rep = validate(args.path, require_official=args.require_official)
    for p in rep.problems:
        print(str(p))
    for k, v in rep.checks.items():
        print(f"check {k}: {v}")
    for name, why in rep.official.items():
        print(f"official {name}: {'ran' if why is None else 'NOT RUN (' + why + ')'}")
    print(f"{'VALID' if rep.ok else 'INVALID'}: {args.path}")
    _dump(args.json, rep.to_dict())
    return 0 if rep.ok else 1


def _dump(dest, obj):
    if not dest:
        return
    text = json.dumps(obj, indent=2, default=str)
    if dest == "-":
        sys.stdout.write(text + "\n")
    else:
        from rigpapr_io.atomic import atomic_write_text

        atomic_write_text(Path(dest), text + "\n")
