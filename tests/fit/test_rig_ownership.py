"""Auto-rig weights follow the LBS convention: the points along a bone (parent joint p -> child
joint c) move with p's transform, so they are weighted to p (the bone's head), as in glTF /
Blender skins; the region beyond a leaf joint goes to the leaf (settings.leaf_tips)."""

from __future__ import annotations

import numpy as np

from rigpapr_fit.rig import RigSettings, autorig, preset, read_rignet, transfer_rig
from rigpapr_fit.rig.creatures import Capsule, Creature, biped
from rigpapr_fit.rig.weights import segment_distances


def _arm():
    """A straight capsule along +x from 0 to 2.6 (radius 0.15) and its two-bone chain 0 -> 1 -> 2."""
    c = Creature("arm", [Capsule(np.zeros(3), np.array([2.6, 0.0, 0.0]), 0.15)], 1)
    return c, c.sample(4000, noise=0.002, seed=3)


def test_bring_your_own_chain_weights_each_bone_to_its_head_joint(tmp_path):
    _, pts = _arm()
    # a RigNet text rig with joints/root/hier only (no skin lines): skinned by bone heat
    (tmp_path / "arm.txt").write_text(
        "joints shoulder 0 0 0\njoints elbow 1 0 0\njoints hand 2 0 0\n"
        "root shoulder\nhier shoulder elbow\nhier elbow hand\n"
    )
    rig = read_rignet(tmp_path / "arm.txt")
    assert rig.weights is None and rig.names == ["shoulder", "elbow", "hand"]
    w = transfer_rig(rig, pts, RigSettings()).weights_dense
    dom = np.argmax(w, 1)
    x = pts[:, 0]
    for lo, hi, joint in [(0.3, 0.7, 0), (1.3, 1.7, 1), (2.2, 2.6, 2)]:
        m = (x > lo) & (x < hi)
        assert m.sum() > 100
        share = np.mean(dom[m] == joint)
        assert share > 0.95, (lo, hi, rig.names[joint], share)  # crediting the child would give ~0
    # the middle of the first bone is almost rigidly the shoulder's
    mid = (x > 0.4) & (x < 0.6)
    assert w[mid, 0].mean() > 0.9, w[mid].mean(0)
    # without leaf tips every weight belongs to a bone's head: the leaf joint gets nothing
    w2 = transfer_rig(rig, pts, RigSettings(leaf_tips=False)).weights_dense
    assert np.all(w2[:, 2] == 0) and np.mean(np.argmax(w2[x > 2.2], 1) == 1) > 0.95


def test_auto_rig_weights_each_bone_to_its_head_joint():
    c = biped()
    pts = c.sample(12000, noise=0.002, seed=4)
    r = autorig(pts, preset("quick"))
    par = r.parents
    bones = np.arange(1, r.num_joints)
    a, b = r.joint_positions[par[bones]], r.joint_positions[bones]
    d, _ = segment_distances(pts, a, b)
    k = np.argmin(d, 1)
    ab = b[k] - a[k]
    t = np.einsum("nk,nk->n", pts - a[k], ab) / np.maximum((ab * ab).sum(1), 1e-12)
    # points along the middle of a bone, and much closer to it than to any other bone
    d2 = np.sort(d, 1)
    m = (t > 0.3) & (t < 0.7) & (d2[:, 1] > 1.5 * d2[:, 0])
    assert m.sum() > 500
    dom = np.argmax(r.weights_dense[m], 1)
    head, tail = par[bones[k[m]]], bones[k[m]]
    assert np.mean(dom == head) > 0.8, np.mean(dom == head)
    assert np.mean(dom == tail) < 0.1, np.mean(dom == tail)
