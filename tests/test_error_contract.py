"""The error contract (docs/errors.md) held by every verb of both command lines: a bad input is exit
status 1 and one line on stderr naming the input, never a traceback; a bad option is status 2."""

from __future__ import annotations

import json

import pytest

from rigpapr_fit.cli import FIT_VERBS, VERBS, main
from rigpapr_io.cli import IO_VERBS, EXIT_FAILED, EXIT_USAGE

from testkit import FOX


@pytest.fixture(scope="module")
def bad(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad")
    (d / "garbage.glb").write_bytes(b"glTF\x02\x00\x00\x00" + b"\xff" * 40)
    (d / "empty_dir").mkdir()
    return d


def _bad_args(verb: str, d, tmp):
    g = str(d / "garbage.glb")
    return {
        "info": [g],
        "validate": [g],
        "convert": [g, str(tmp / "out.usdc")],
        "render": [g, "--out", str(tmp / "r")],
        "view": [g, "--no-browser"],
        "synth": [g, "--out", str(tmp / "s")],
        "pretrain": [str(d / "empty_dir"), "--out", str(tmp / "c.npz")],
        "rig": [g, "--out", str(tmp / "rig.usdc")],
        "fit": [
            "--cloud",
            g,
            "--video",
            str(d / "empty_dir"),
            "--camera",
            str(d / "none.json"),
            "--out",
            str(tmp / "f"),
        ],
        "eval": [g, "--gt", str(d / "empty_dir")],
        "batch": [g, "--out", str(tmp / "batch")],
        "demo": ["--sample", str(d / "empty_dir"), "--out", str(tmp / "demo")],
    }[verb]


def test_every_verb_is_covered():
    assert set(VERBS) == set(IO_VERBS) | set(FIT_VERBS)
    assert set(VERBS) == {
        "info",
        "validate",
        "convert",
        "render",
        "view",
        "synth",
        "pretrain",
        "rig",
        "fit",
        "eval",
        "batch",
        "demo",
    }


@pytest.mark.parametrize("verb", sorted(VERBS))
def test_a_bad_input_is_status_1_and_one_line(verb, bad, tmp_path, capsys):
    rc = main([verb, *_bad_args(verb, bad, tmp_path)])
    out, err = capsys.readouterr()
    assert rc == EXIT_FAILED, (verb, out, err)
    if verb == "validate":  # its report is its output: the problems on stdout, the verdict last
        assert err == "" and out.strip().splitlines()[-1] == f"INVALID: {bad / 'garbage.glb'}", (
            out,
            err,
        )
        return
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"rigpapr {verb}: error: "), err
    assert "Traceback" not in err and "internal error" not in err
    assert str(bad) in lines[0], lines[0]  # names the input


@pytest.mark.parametrize("verb", sorted(VERBS))
def test_a_bad_option_is_a_usage_error(verb, capsys):
    with pytest.raises(SystemExit) as e:
        main([verb, "--no-such-option"])
    assert e.value.code == EXIT_USAGE
    assert "Traceback" not in capsys.readouterr().err


def test_unknown_verb_and_no_verb(capsys):
    assert main(["frobnicate"]) == EXIT_USAGE
    assert main([]) == EXIT_USAGE
    capsys.readouterr()


def test_roundtrip_keeps_going_past_a_bad_file(bad, tmp_path, capsys):
    import shutil

    folder = tmp_path / "mixed"
    folder.mkdir()
    shutil.copy(FOX, folder / "a_fox.glb")
    shutil.copy(bad / "garbage.glb", folder / "b_garbage.glb")
    (folder / "c_text.gltf").write_text('{"asset": {"version": "2.0"}, "nodes": [{"rotation": 5}]}')
    shutil.copy(FOX, folder / "d_fox.glb")
    report = tmp_path / "report" / "rt.json"
    rc = main(["validate", "--roundtrip", str(folder), "--json", str(report)])
    out, err = capsys.readouterr()
    assert rc == EXIT_FAILED and "Traceback" not in err
    rep = json.loads(report.read_text())
    assert [a["ok"] for a in rep["assets"]] == [True, False, False, True]
    assert rep["passed"] == 2 and rep["failed"] == 2
    assert all("internal" not in a for a in rep["assets"]), rep["assets"]
    assert (
        "b_garbage.glb" in rep["assets"][1]["error"] and "c_text.gltf" in rep["assets"][2]["error"]
    )
    assert out.count("FAIL") == 2 and out.count("ok ") == 2
