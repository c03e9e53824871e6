"""The reading verbs through the real console entry point: info, convert, validate, --roundtrip."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import rigpapr_io
from rigpapr_fit.cli import main
from rigpapr_io.synthetic import random_asset

from testkit import FOX


def test_help_lists_every_verb(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    for verb in (
        "synth",
        "pretrain",
        "rig",
        "fit",
        "eval",
        "demo",
        "info",
        "validate",
        "convert",
        "render",
        "view",
    ):
        assert f"  {verb}" in out


def test_unknown_verb_exit_2(capsys):
    assert main(["frobnicate"]) == 2
    assert "unknown verb" in capsys.readouterr().err


def test_info_json_reports_counts_and_tree(tmp_path, capsys):
    a = random_asset(n=64, k=4, b=5)
    p = rigpapr_io.save(a, tmp_path / "a.usdc")
    assert main(["info", str(p), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["points"] == 64 and d["joints"] == 5 and d["influences_per_point"] == 4
    assert [c["name"] for c in d["clips"]] == ["clip0", "clip1"]
    assert d["joint_tree"][1]["parent"] == a.skeleton.names[a.skeleton.parents[1]]
    assert d["provenance"]["metrics"] == {"psnr": 30.5}


@pytest.mark.parametrize("chain", [(".glb", ".usdc", ".usda", ".gltf", ".usdz", ".glb")])
def test_convert_chain_preserves_everything(tmp_path, chain):
    a = random_asset(n=50, k=8, b=6)
    src = rigpapr_io.save(a, tmp_path / f"a0{chain[0]}")
    for i, suffix in enumerate(chain[1:], 1):
        dst = tmp_path / f"a{i}{suffix}"
        assert main(["convert", str(src), str(dst)]) == 0
        src = dst
    b = rigpapr_io.load(src)
    assert a.differences(b, weight_tol=2e-7) == []


def test_fox_glb_to_usdc_to_glb_round_trip(tmp_path):
    fox = rigpapr_io.load(FOX)
    assert main(["convert", str(FOX), str(tmp_path / "fox.usdc")]) == 0
    assert main(["convert", str(tmp_path / "fox.usdc"), str(tmp_path / "fox.glb")]) == 0
    back = rigpapr_io.load(tmp_path / "fox.glb")
    assert fox.differences(back) == []
    assert np.array_equal(fox.pose(5, "Run"), back.pose(5, "Run"))


def test_validate_exit_status(tmp_path, capsys):
    p = rigpapr_io.save(random_asset(n=40), tmp_path / "ok.usdc")
    assert main(["validate", str(p)]) == 0
    assert "VALID" in capsys.readouterr().out
    bad = tmp_path / "bad.usdc"
    bad.write_bytes(p.read_bytes()[: len(p.read_bytes()) // 2])
    rc = main(["validate", str(bad)])
    out = capsys.readouterr()
    assert rc == 1 and str(bad) in (out.out + out.err)


def test_validate_roundtrip_folder_report_and_status(tmp_path):
    folder = tmp_path / "assets"
    folder.mkdir()
    rigpapr_io.save(random_asset(n=30, seed=1), folder / "a.glb")
    rigpapr_io.save(random_asset(n=30, seed=2, k=8), folder / "b.usdc")
    shutil.copy(FOX, folder / "fox.glb")
    report = tmp_path / "report.json"
    cmd = [
        sys.executable,
        "-m",
        "rigpapr_fit.cli",
        "validate",
        "--roundtrip",
        str(folder),
        "--json",
        str(report),
    ]
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    d = json.loads(report.read_text())
    assert d["passed"] == 3 and d["failed"] == 0
    (folder / "broken.glb").write_bytes(b"glTF" + bytes(40))
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 1
    d = json.loads(report.read_text())
    failed = [i for i in d["assets"] if not i["ok"]]
    assert [Path(i["path"]).name for i in failed] == ["broken.glb"] and "broken.glb" in failed[0][
        "error"
    ]


def test_a_foreign_file_loads_with_the_same_provenance_every_time():
    """A file without RigPAPR provenance (the Fox) gets its own modification time as ``created``, so two loads
    a second apart compare equal (they did not, and a slow round trip reported "provenance differs")."""
    import time

    a = rigpapr_io.load(FOX)
    time.sleep(1.1)
    b = rigpapr_io.load(FOX)
    assert a.provenance.to_dict() == b.provenance.to_dict()
    assert a.provenance.created.startswith("20") and a.provenance.created.endswith("+00:00")


def test_the_command_line_applies_the_process_tuning(tmp_path):
    """``rigpapr VERB`` tunes the process (allocator, numba threading layer) before running the verb; the
    library on its own does not (tests/io/test_render.py::test_process_tuning_happens_only_when_asked)."""
    import os
    import platform

    code = (
        "import os, sys\n"
        "from rigpapr_fit.cli import main\n"
        "from rigpapr_io import malloc_tuning\n"
        "assert main(['info', sys.argv[1]]) == 0\n"
        "print(malloc_tuning._state.get('applied'), os.environ.get('NUMBA_THREADING_LAYER'))\n"
    )
    env = {
        k: v
        for k, v in os.environ.items()
        if not k.startswith(("MALLOC_", "NUMBA_THREADING", "RIGPAPR_MALLOC"))
    }
    r = subprocess.run(
        [sys.executable, "-c", code, str(FOX)], capture_output=True, text=True, env=env
    )
    assert r.returncode == 0, r.stderr[-2000:]
    applied, layer = r.stdout.split()[-2:]
    glibc = platform.system() == "Linux" and platform.libc_ver()[0] == "glibc"
    assert applied == ("True" if glibc else "False") and layer == "workqueue", r.stdout


def test_validate_says_when_the_official_validator_did_not_run_and_require_official_fails(
    tmp_path, capsys, monkeypatch
):
    glb = rigpapr_io.save(random_asset(n=40), tmp_path / "a.glb")
    # found in this source checkout's tools/node: it runs
    assert main(["validate", "--require-official", str(glb)]) == 0
    out = capsys.readouterr().out
    assert "official gltf-validator: ran" in out and "check khronos.numErrors: 0" in out
    # not found: a WARNING line and still VALID; with --require-official INVALID, exit 1
    monkeypatch.setenv("RIGPAPR_NODE_DIR", str(tmp_path / "no-node-here"))
    assert main(["validate", str(glb)]) == 0
    out = capsys.readouterr().out
    assert "WARNING [gltf-validator]" in out and "did not run" in out and "no-node-here" in out
    assert "official gltf-validator: NOT RUN" in out and "VALID" in out
    assert (
        main(["validate", "--require-official", "--json", str(tmp_path / "r.json"), str(glb)]) == 1
    )
    out = capsys.readouterr().out
    assert "ERROR   [gltf-validator]" in out and "INVALID" in out
    report = json.loads((tmp_path / "r.json").read_text())
    assert not report["ok"] and "no-node-here" in report["official"]["gltf-validator"]
    # USD: UsdValidation ran; when it does not (here: switched off), require_official makes the file invalid
    usd = rigpapr_io.save(random_asset(n=40), tmp_path / "a.usdc")
    assert main(["validate", "--require-official", str(usd)]) == 0
    assert "official UsdValidation: ran" in capsys.readouterr().out
    r = rigpapr_io.validate(usd, usd_validators=False)
    assert r.ok and r.official_not_run().keys() == {"UsdValidation"}
    assert not rigpapr_io.validate(usd, usd_validators=False, require_official=True).ok


def test_the_khronos_validator_is_found_in_rigpapr_node_dir_and_in_the_cache(tmp_path, monkeypatch):
    """The three places of rigpapr_io.node_tools, each with the real validator (the checkout's tools/node
    packages, reached through $RIGPAPR_NODE_DIR or a link in the cache folder)."""
    from rigpapr_io import node_tools
    from rigpapr_io.gltf import khronos_available, run_khronos_validator

    from testkit import NODE_DIR

    glb = rigpapr_io.save(random_asset(n=40), tmp_path / "a.glb")
    monkeypatch.setenv("RIGPAPR_NODE_DIR", str(NODE_DIR))
    assert khronos_available() is None and run_khronos_validator(glb)["issues"]["numErrors"] == 0
    # no env, no source checkout: the cache folder
    monkeypatch.delenv("RIGPAPR_NODE_DIR")
    monkeypatch.setattr(node_tools, "SOURCE_NODE_DIR", tmp_path / "not-a-checkout")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    assert (
        "npm install --prefix" in khronos_available()
        and str(tmp_path / "cache") in khronos_available()
    )
    cache = tmp_path / "cache" / "rigpapr" / "node"
    cache.mkdir(parents=True)
    (cache / "node_modules").symlink_to(NODE_DIR / "node_modules")
    assert node_tools.node_dirs() == [tmp_path / "not-a-checkout", cache]
    assert khronos_available() is None and run_khronos_validator(glb)["issues"]["numErrors"] == 0
