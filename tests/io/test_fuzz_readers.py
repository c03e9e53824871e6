"""A seeded fuzz of the asset readers in the default suite (tests/fuzzkit.py): 1,000 single mutations
of glTF JSON (an ordinary skinned glTF and a rigpapr one), of .glb bytes and of .usda attribute
values, each read with ``rigpapr_io.load`` and checked with the format's own validation. Every
case must be read or refused with a project error; none may raise anything else (the readers' last
guard counts as a crash here), and the process's memory must stay bounded."""

from __future__ import annotations

from fuzzkit import KINDS, fuzz

CASES = 1000
SEED = 20261220


def test_readers_survive_a_thousand_mutations(tmp_path):
    res = fuzz(CASES, SEED, tmp_path)
    assert len(res.cases) == CASES
    crashed = res.crashed()
    assert crashed == [], "\n".join(f"{c.kind} | {c.description} | {c.error}" for c in crashed[:10])
    for (
        kind
    ) in KINDS:  # the mutations reach both outcomes: they are neither all harmless nor all trivial
        n = res.counts(kind)
        assert n["refused"] > 0, (kind, n)
    assert sum(res.counts(k)["ok"] for k in KINDS) > 0
    # bounded memory: no case allocates what a file merely declares (ru_maxrss is the process's peak)
    assert res.peak_rss_mb - res.start_rss_mb < 1024, (res.start_rss_mb, res.peak_rss_mb)
