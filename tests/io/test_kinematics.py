"""Rotations, FK and LBS: gradcheck in float64 and checks against independent numpy/scipy math."""

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from rigpapr_io import kinematics as K


def rand_aa(n, seed=0, scale=1.0):
    return torch.tensor(
        np.random.default_rng(seed).normal(size=(n, 3)) * scale, dtype=torch.float64
    )


def test_axis_angle_matrix_matches_scipy():
    w = rand_aa(64, scale=1.5)
    ref = Rotation.from_rotvec(w.numpy()).as_matrix()
    assert np.abs(K.axis_angle_to_matrix(w).numpy() - ref).max() < 1e-12


def test_quaternion_order_is_wxyz_and_matches_scipy():
    w = rand_aa(64, seed=1)
    q = K.axis_angle_to_quat(w).numpy()
    ref = Rotation.from_rotvec(w.numpy()).as_quat()  # xyzw
    assert np.abs(q - ref[:, [3, 0, 1, 2]]).max() < 1e-12
    assert (
        np.abs(
            K.quat_to_matrix(torch.tensor(q)).numpy() - Rotation.from_rotvec(w.numpy()).as_matrix()
        ).max()
        < 1e-12
    )


def test_round_trips_including_near_pi_and_zero():
    w = torch.cat(
        [
            rand_aa(32, seed=2),
            torch.zeros(1, 3, dtype=torch.float64),
            torch.tensor([[np.pi - 1e-4, 0, 0], [0, 1e-9, 0]], dtype=torch.float64),
        ]
    )
    m = K.axis_angle_to_matrix(w)
    q = K.matrix_to_quat(m)
    assert torch.allclose(K.quat_to_matrix(q), m, atol=1e-10)
    assert torch.allclose(K.axis_angle_to_matrix(K.quat_to_axis_angle(q)), m, atol=1e-10)


def test_quat_multiply_composes_like_matrices():
    a, b = K.axis_angle_to_quat(rand_aa(16, 3)), K.axis_angle_to_quat(rand_aa(16, 4))
    lhs = K.quat_to_matrix(K.quat_multiply(a, b))
    assert torch.allclose(lhs, K.quat_to_matrix(a) @ K.quat_to_matrix(b), atol=1e-12)


def test_slerp_midpoint_is_half_angle():
    a = K.axis_angle_to_quat(torch.zeros(1, 3, dtype=torch.float64))
    b = K.axis_angle_to_quat(torch.tensor([[0, 1.2, 0]], dtype=torch.float64))
    mid = K.quat_slerp(a, b, 0.5)
    assert torch.allclose(
        K.quat_to_axis_angle(mid), torch.tensor([[0, 0.6, 0]], dtype=torch.float64), atol=1e-12
    )


@pytest.mark.parametrize("fn", [K.axis_angle_to_matrix, K.axis_angle_to_quat])
def test_gradcheck_axis_angle(fn):
    for w in (rand_aa(4, 5), torch.zeros(2, 3, dtype=torch.float64), rand_aa(2, 6, 1e-5)):
        assert torch.autograd.gradcheck(fn, (w.clone().requires_grad_(),))


def test_gradcheck_quat_functions():
    q = K.axis_angle_to_quat(rand_aa(4, 7)).requires_grad_()
    assert torch.autograd.gradcheck(K.quat_to_matrix, (q,))
    assert torch.autograd.gradcheck(K.quat_to_axis_angle, (q,))
    m = K.axis_angle_to_matrix(rand_aa(4, 8)).requires_grad_()
    assert torch.autograd.gradcheck(K.matrix_to_quat, (m,))


def _numpy_fk(parents, local):
    world = np.zeros_like(local)
    for b, p in enumerate(parents):
        world[b] = local[b] if p < 0 else world[p] @ local[b]
    return world


def _chain(b=5, seed=0):
    rng = np.random.default_rng(seed)
    parents = [-1] + [int(rng.integers(0, j)) for j in range(1, b)]
    t = torch.tensor(rng.normal(size=(b, 3)), dtype=torch.float64)
    q = K.axis_angle_to_quat(torch.tensor(rng.normal(size=(b, 3)), dtype=torch.float64))
    s = torch.tensor(rng.uniform(0.5, 1.5, size=(b, 3)), dtype=torch.float64)
    return parents, t, q, s


def test_fk_matches_numpy_and_gradcheck():
    parents, t, q, s = _chain()
    local = K.compose_trs(t, q, s)
    world = K.forward_kinematics(parents, local)
    ref = _numpy_fk(parents, local.numpy())
    assert np.abs(world.numpy() - ref).max() < 1e-12
    # local = T R S applied to a column vector: scale first, then rotate, then translate
    v = np.array([0.3, -0.2, 0.5])
    expect = K.quat_to_matrix(q[1]).numpy() @ (s[1].numpy() * v) + t[1].numpy()
    assert np.allclose((local[1].numpy() @ np.r_[v, 1])[:3], expect)

    def f(tt, qq):
        return K.forward_kinematics(parents, K.compose_trs(tt, qq, s))

    assert torch.autograd.gradcheck(f, (t.clone().requires_grad_(), q.clone().requires_grad_()))


def test_fk_rejects_child_before_parent():
    with pytest.raises(ValueError, match="parents must come before"):
        K.forward_kinematics([-1, 2, 0], torch.eye(4).repeat(3, 1, 1))


def _lbs_setup(n=50, b=5, k=3, seed=1):
    rng = np.random.default_rng(seed)
    pts = torch.tensor(rng.normal(size=(n, 3)), dtype=torch.float64)
    idx = torch.tensor(np.stack([rng.choice(b, k, replace=False) for _ in range(n)]))
    w = torch.tensor(rng.random((n, k)), dtype=torch.float64)
    w = w / w.sum(1, keepdim=True)
    parents, t, q, s = _chain(b, seed)
    mats = K.forward_kinematics(parents, K.compose_trs(t, q, s))
    return pts, idx, w, mats


def test_lbs_matches_bruteforce_and_dense():
    pts, idx, w, mats = _lbs_setup()
    out = K.lbs(pts, idx, w, mats, chunk=7).numpy()
    ref = np.zeros((len(pts), 3))
    for i in range(len(pts)):
        for kk in range(idx.shape[1]):
            ref[i] += w[i, kk].item() * (mats[idx[i, kk]].numpy() @ np.r_[pts[i].numpy(), 1])[:3]
    assert np.abs(out - ref).max() < 1e-12
    dense = torch.zeros(len(pts), mats.shape[0], dtype=torch.float64).scatter_add_(1, idx, w)
    assert np.abs(K.lbs_dense(pts, dense, mats).numpy() - ref).max() < 1e-12
    # batched frames
    two = K.lbs(pts, idx, w, torch.stack([mats, mats]))
    assert two.shape == (2, len(pts), 3) and np.abs(two[1].numpy() - ref).max() < 1e-12


def test_lbs_gradcheck():
    pts, idx, w, mats = _lbs_setup(n=6, b=3, k=2)
    assert torch.autograd.gradcheck(
        lambda p, ww, m: K.lbs(p, idx, ww, m),
        (pts.requires_grad_(), w.requires_grad_(), mats.requires_grad_()),
    )
    dense = torch.rand(6, 3, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(
        lambda d, m: K.lbs_dense(pts.detach(), d, m), (dense, mats.detach().requires_grad_())
    )


def test_shape_errors_are_clear():
    with pytest.raises(ValueError, match=r"points: expected shape \[..., 3\]"):
        K.lbs(
            torch.zeros(4, 2),
            torch.zeros(4, 1, dtype=torch.long),
            torch.ones(4, 1),
            torch.eye(4)[None],
        )
    with pytest.raises(ValueError, match="joint_indices"):
        K.lbs(
            torch.zeros(4, 3),
            torch.zeros(3, 1, dtype=torch.long),
            torch.ones(4, 1),
            torch.eye(4)[None],
        )


def test_compiled_lbs_matches_torch_twin():
    from rigpapr_io.lbs_numba import lbs_numpy

    pts, idx, w, mats = _lbs_setup(n=500, b=6, k=4, seed=3)
    w[:, -1] = 0  # an empty slot
    w = w / w.sum(1, keepdim=True)
    got = lbs_numpy(pts.float().numpy(), idx.numpy(), w.float().numpy(), mats.numpy())
    ref = K.lbs(pts.float().double(), idx, w.float().double(), mats).numpy()
    assert got.dtype == np.float32 and np.abs(got - ref).max() < 1e-6 * np.abs(ref).max()


# ----------------------------------------------------------------------------- the singular points
def _finite_grad(fn, x):
    x = x.clone().requires_grad_(True)
    fn(x).sum().backward()
    assert torch.isfinite(x.grad).all(), x.grad
    return x.grad


def _one_sided_difference(fn, x, h=1e-7):
    """d sum(fn) / dx by forward differences in float64 (an independent evaluation of the gradient)."""
    out = torch.zeros_like(x)
    base = fn(x).sum()
    for i in range(x.numel()):
        d = torch.zeros_like(x).reshape(-1)
        d[i] = h
        out.reshape(-1)[i] = (fn(x + d.reshape(x.shape)).sum() - base) / h
    return out


def test_slerp_of_equal_quaternions_has_finite_exact_gradients():
    """acos(1) has no derivative; slerp of equal (or opposite) keys still has one: the gradient of the
    linear limit, which the finite differences of the true slerp agree with."""
    rng = np.random.default_rng(5)
    q = torch.tensor(rng.normal(size=(3, 4)), dtype=torch.float64)
    q = q / q.norm(dim=-1, keepdim=True)
    for b in (q, -q):
        for t in (0.0, 0.3, 1.0):
            ga = _finite_grad(lambda a: K.quat_slerp(a, b, t), q)
            gb = _finite_grad(lambda x: K.quat_slerp(q, x, t), b)
            assert torch.allclose(
                ga, _one_sided_difference(lambda a: K.quat_slerp(a, b, t), q), atol=1e-5
            )
            assert torch.allclose(
                gb, _one_sided_difference(lambda x: K.quat_slerp(q, x, t), b), atol=1e-5
            )
        assert torch.autograd.gradcheck(
            lambda a, x: K.quat_slerp(a, x, 0.3),
            (q.clone().requires_grad_(), b.clone().requires_grad_()),
        )
    # the value there is the key itself, as scipy's Slerp gives
    assert torch.allclose(K.quat_slerp(q, q, 0.3), q, atol=1e-15)


def test_axis_angle_at_pi_and_at_zero_has_finite_exact_gradients():
    # axis-angle -> matrix / quaternion at |w| = pi and at 0: gradcheck (central differences)
    x = torch.tensor(
        [[np.pi, 0, 0], [0, -np.pi, 0], [0.0, 0, 0], [np.pi / np.sqrt(3)] * 3], dtype=torch.float64
    )
    for fn in (K.axis_angle_to_matrix, K.axis_angle_to_quat):
        _finite_grad(fn, x)
        assert torch.autograd.gradcheck(fn, (x.clone().requires_grad_(),))
    # quaternion -> axis-angle at angle pi (w = 0): the map flips the sign of q for w < 0, so it is
    # continuous only from the w > 0 side; the gradient is that side's, checked by forward differences
    qpi = torch.tensor([[0.0, 1, 0, 0], [0.0, 0.6, 0, 0.8]], dtype=torch.float64)
    g = _finite_grad(K.quat_to_axis_angle, qpi)
    w_side = _one_sided_difference(K.quat_to_axis_angle, qpi)
    assert torch.allclose(g, w_side, atol=1e-5)
    ref = Rotation.from_quat(qpi.numpy()[:, [1, 2, 3, 0]]).as_rotvec()
    assert np.allclose(np.abs(K.quat_to_axis_angle(qpi).numpy()), np.abs(ref), atol=1e-12)
    # ... and at the zero rotation
    q0 = torch.tensor([[1.0, 0, 0, 0]], dtype=torch.float64)
    _finite_grad(K.quat_to_axis_angle, q0)
    assert torch.autograd.gradcheck(K.quat_to_axis_angle, (q0.clone().requires_grad_(),))
