r"""Compiled rigid-body dynamics over a kinematic tree (see :mod:`tvic.models._tree`).

Conventions. Bodies ``k = 0..n-1``, ``parent[k] < k`` (``-1``: the fixed base). Body ``k``
turns (``jtype 0``) or slides (``jtype 1``) along the unit axis ``axis[k]`` of its joint
frame; the joint frame sits at ``(Rp[k], pp[k])`` in the parent's frame, so the body's
placement in its parent is ``(Rp R_a(q), pp)`` (revolute) or ``(Rp, pp + Rp a q)``
(prismatic), Pinocchio's ``jointPlacements[k] * joint.M(q)``.

Spatial vectors are angular-first 6-vectors in the world frame, at the world origin:
a motion :math:`(\omega, u)`, :math:`u` the velocity of the body point at the origin; a
force :math:`(n, f)`, :math:`n` the moment about the origin. Motion cross product
:math:`(\omega, u)\times(\omega', u') = (\omega\times\omega', \omega\times u' + u\times\omega')`,
force cross product :math:`(\omega, u)\times^*(n, f) = (\omega\times n + u\times f, \omega\times f)`.

Inertias. Body ``k``'s 10 parameters :math:`\pi_k = (m, h, I_o)`, :math:`h = m c` and
:math:`I_o` about the joint-frame origin in joint-frame axes (Pinocchio's
``toDynamicParameters`` order), are moved to the world frame linearly (no division by the
mass, so any :math:`\rho`, physical or not, is evaluated exactly by linearity): with the
body at :math:`(R, p)`, :math:`h_w = R h`,

.. math::

    m_O = m,\quad h_O = h_w + m p,\quad
    I_O = R I_o R^T + m(\|p\|^2 \mathbb 1 - p p^T) + 2 (p\cdot h_w)\mathbb 1 - p h_w^T - h_w p^T,

stored as ``(m, h_O, I_O[xx, xy, yy, xz, yz, zz])``. The spatial inertia acts on a motion
as :math:`(I_O\omega + h_O\times u,\ m u - h_O\times\omega)`.

Algorithms (all in the world frame, no allocation):

- CRBA: :math:`M_{ji} = S_j^T I^c_i S_i` for :math:`j \preceq i`, :math:`I^c` the composite
  inertias;
- Coriolis (Christoffel-consistent; Echeandia and Wensing's form, also Pinocchio's
  ``computeCoriolisMatrix``): :math:`C = \sum_k J_k^T (I_k \dot J_k + B_k J_k)` with
  :math:`\dot S_j = v_j \times S_j` and
  :math:`B_k = \tfrac12[(v_k\times^*) I_k - I_k (v_k\times) + (I_k v_k)\bar\times^*]`,
  :math:`(f\bar\times^*) m = m \times^* f`. The first part is half the inertia's rate
  :math:`\dot I_k`, itself a spatial inertia :math:`(0, \dot h, \dot I_O)` with
  :math:`\dot h = m u + \omega\times h` and
  :math:`\dot I_O = 2(h\cdot u)\mathbb 1 - u h^T - h u^T + [\omega]_\times I_O - I_O[\omega]_\times`;
  the second is linear in the momentum :math:`I_k v_k`. So the subtree sums are 10 + 6
  numbers per body, no 6x6 matrix: with :math:`\dot I^c_i`, :math:`\mathcal h^c_i` the
  composites, :math:`B^c_i S = \tfrac12 \dot I^c_i S + \tfrac12 S\times^*\mathcal h^c_i`,
  :math:`B^{cT}_i S = \tfrac12 \dot I^c_i S - \tfrac12 S\times^*\mathcal h^c_i`, and for
  :math:`j\preceq i`: :math:`C_{ji} = S_j^T(I^c_i\dot S_i + B^c_i S_i)`,
  :math:`C_{ij} = \dot S_j^T I^c_i S_i + S_j^T B^{cT}_i S_i`;
- RNEA: :math:`a_k = a_{\lambda} + \dot S_k \dot q_k + S_k\ddot q_k`, :math:`a_{base} = (0, -g)`,
  :math:`f_k = I_k a_k + v_k\times^* I_k v_k`, :math:`\tau_i = S_i^T\sum_{k\succeq i} f_k`;
- gravity: :math:`N_i = S_i^T I^c_i (0, -g)`;
- Slotine-Li regressor, directly: with :math:`v_k, w_k` the body velocities of
  :math:`\dot q` and :math:`w` and :math:`\alpha_k = \alpha_\lambda + S_k a_k + \dot S_k w_k`
  (:math:`\alpha_{base} = (0,-g)`), the body force of
  :math:`M a + C(q,\dot q) w + N` is
  :math:`f_k = I_k(\alpha_k - \tfrac12 v_k\times w_k) + \tfrac12[v_k\times^* I_k w_k +
  w_k\times^* I_k v_k]`, linear in :math:`\pi_k`; in body ``k``'s own frame it is
  :math:`G_k\pi_k` (a 6x10 matrix), and :math:`Y_{i,k} = S_i^{(k)T} G_k` for
  :math:`i\preceq k`.
"""
import numpy as np

from .._nb import cholesky_solve_into, kernel

# --------------------------------------------------------------------------- kinematics


@kernel
def kinematics(d, w, q):
    """World placements ``w.R[k], w.P[k]`` and world joint axes ``w.S[k]`` at ``q``."""
    n = q.shape[0]
    R, P, S, Rl = w.R, w.P, w.S, w.Rl
    for k in range(n):
        a0 = d.axis[k, 0]
        a1 = d.axis[k, 1]
        a2 = d.axis[k, 2]
        if d.jtype[k] == 0:
            c = np.cos(q[k])
            s = np.sin(q[k])
            t = 1.0 - c
            j00 = c + t * a0 * a0
            j01 = t * a0 * a1 - s * a2
            j02 = t * a0 * a2 + s * a1
            j10 = t * a0 * a1 + s * a2
            j11 = c + t * a1 * a1
            j12 = t * a1 * a2 - s * a0
            j20 = t * a0 * a2 - s * a1
            j21 = t * a1 * a2 + s * a0
            j22 = c + t * a2 * a2
            for i in range(3):
                x0 = d.Rp[k, i, 0]
                x1 = d.Rp[k, i, 1]
                x2 = d.Rp[k, i, 2]
                Rl[k, i, 0] = x0 * j00 + x1 * j10 + x2 * j20
                Rl[k, i, 1] = x0 * j01 + x1 * j11 + x2 * j21
                Rl[k, i, 2] = x0 * j02 + x1 * j12 + x2 * j22
                w.pl[k, i] = d.pp[k, i]
        else:
            qk = q[k]
            for i in range(3):
                Rl[k, i, 0] = d.Rp[k, i, 0]
                Rl[k, i, 1] = d.Rp[k, i, 1]
                Rl[k, i, 2] = d.Rp[k, i, 2]
                w.pl[k, i] = d.pp[k, i] + qk * (d.Rp[k, i, 0] * a0 + d.Rp[k, i, 1] * a1
                                                 + d.Rp[k, i, 2] * a2)
        par = d.parent[k]
        if par < 0:
            for i in range(3):
                P[k, i] = w.pl[k, i]
                for j in range(3):
                    R[k, i, j] = Rl[k, i, j]
        else:
            for i in range(3):
                P[k, i] = P[par, i] + (R[par, i, 0] * w.pl[k, 0] + R[par, i, 1] * w.pl[k, 1]
                                       + R[par, i, 2] * w.pl[k, 2])
                for j in range(3):
                    R[k, i, j] = (R[par, i, 0] * Rl[k, 0, j] + R[par, i, 1] * Rl[k, 1, j]
                                  + R[par, i, 2] * Rl[k, 2, j])
        # world axis of the joint (R a: the joint rotation leaves its axis unchanged)
        e0 = R[k, 0, 0] * a0 + R[k, 0, 1] * a1 + R[k, 0, 2] * a2
        e1 = R[k, 1, 0] * a0 + R[k, 1, 1] * a1 + R[k, 1, 2] * a2
        e2 = R[k, 2, 0] * a0 + R[k, 2, 1] * a1 + R[k, 2, 2] * a2
        if d.jtype[k] == 0:
            S[k, 0] = e0
            S[k, 1] = e1
            S[k, 2] = e2
            # u = p x omega: velocity at the origin of a rotation about an axis through p
            S[k, 3] = P[k, 1] * e2 - P[k, 2] * e1
            S[k, 4] = P[k, 2] * e0 - P[k, 0] * e2
            S[k, 5] = P[k, 0] * e1 - P[k, 1] * e0
        else:
            S[k, 0] = 0.0
            S[k, 1] = 0.0
            S[k, 2] = 0.0
            S[k, 3] = e0
            S[k, 4] = e1
            S[k, 5] = e2


@kernel
def velocities(d, S, dq, V):
    """Body velocities ``V[k] = V[parent] + S[k] dq[k]`` (world, at the origin)."""
    n = dq.shape[0]
    for k in range(n):
        par = d.parent[k]
        for r in range(6):
            V[k, r] = S[k, r] * dq[k] + (V[par, r] if par >= 0 else 0.0)


@kernel
def _mcross_into(X, i, Y, j, out, o):
    """``out[o] = X[i] x Y[j]`` (spatial motion cross product; rows of (.., 6) arrays)."""
    w0 = X[i, 0]
    w1 = X[i, 1]
    w2 = X[i, 2]
    u0 = X[i, 3]
    u1 = X[i, 4]
    u2 = X[i, 5]
    y0 = Y[j, 0]
    y1 = Y[j, 1]
    y2 = Y[j, 2]
    z0 = Y[j, 3]
    z1 = Y[j, 4]
    z2 = Y[j, 5]
    out[o, 0] = w1 * y2 - w2 * y1
    out[o, 1] = w2 * y0 - w0 * y2
    out[o, 2] = w0 * y1 - w1 * y0
    out[o, 3] = w1 * z2 - w2 * z1 + u1 * y2 - u2 * y1
    out[o, 4] = w2 * z0 - w0 * z2 + u2 * y0 - u0 * y2
    out[o, 5] = w0 * z1 - w1 * z0 + u0 * y1 - u1 * y0


@kernel
def _fcross_add(X, i, F, j, c, out, o):
    """``out[o] += c * (X[i] x* F[j])`` (spatial force cross product)."""
    w0 = X[i, 0]
    w1 = X[i, 1]
    w2 = X[i, 2]
    u0 = X[i, 3]
    u1 = X[i, 4]
    u2 = X[i, 5]
    n0 = F[j, 0]
    n1 = F[j, 1]
    n2 = F[j, 2]
    f0 = F[j, 3]
    f1 = F[j, 4]
    f2 = F[j, 5]
    out[o, 0] += c * (w1 * n2 - w2 * n1 + u1 * f2 - u2 * f1)
    out[o, 1] += c * (w2 * n0 - w0 * n2 + u2 * f0 - u0 * f2)
    out[o, 2] += c * (w0 * n1 - w1 * n0 + u0 * f1 - u1 * f0)
    out[o, 3] += c * (w1 * f2 - w2 * f1)
    out[o, 4] += c * (w2 * f0 - w0 * f2)
    out[o, 5] += c * (w0 * f1 - w1 * f0)


@kernel
def _iapply(I, k, X, j, out, o):
    """``out[o] = I_k X[j]`` for the world inertia row ``I[k] = (m, h, Ixx, Ixy, Iyy, Ixz,
    Iyz, Izz)``: ``(I_O w + h x u, m u - h x w)``."""
    m = I[k, 0]
    h0 = I[k, 1]
    h1 = I[k, 2]
    h2 = I[k, 3]
    w0 = X[j, 0]
    w1 = X[j, 1]
    w2 = X[j, 2]
    u0 = X[j, 3]
    u1 = X[j, 4]
    u2 = X[j, 5]
    out[o, 0] = I[k, 4] * w0 + I[k, 5] * w1 + I[k, 7] * w2 + h1 * u2 - h2 * u1
    out[o, 1] = I[k, 5] * w0 + I[k, 6] * w1 + I[k, 8] * w2 + h2 * u0 - h0 * u2
    out[o, 2] = I[k, 7] * w0 + I[k, 8] * w1 + I[k, 9] * w2 + h0 * u1 - h1 * u0
    out[o, 3] = m * u0 - (h1 * w2 - h2 * w1)
    out[o, 4] = m * u1 - (h2 * w0 - h0 * w2)
    out[o, 5] = m * u2 - (h0 * w1 - h1 * w0)


@kernel
def _dot6(X, i, Y, j):
    return (X[i, 0] * Y[j, 0] + X[i, 1] * Y[j, 1] + X[i, 2] * Y[j, 2] + X[i, 3] * Y[j, 3]
            + X[i, 4] * Y[j, 4] + X[i, 5] * Y[j, 5])


@kernel
def world_inertias(d, w, rho, I):
    """``I[k]``: body ``k``'s inertia in the world frame at the origin (module docstring),
    linear in ``rho``; needs :func:`kinematics` first."""
    n = d.parent.shape[0]
    R, P = w.R, w.P
    for k in range(n):
        b = 10 * k
        m = rho[b]
        hl0 = rho[b + 1]
        hl1 = rho[b + 2]
        hl2 = rho[b + 3]
        # local inertia (symmetric) about the joint-frame origin
        Lxx = rho[b + 4]
        Lxy = rho[b + 5]
        Lyy = rho[b + 6]
        Lxz = rho[b + 7]
        Lyz = rho[b + 8]
        Lzz = rho[b + 9]
        p0 = P[k, 0]
        p1 = P[k, 1]
        p2 = P[k, 2]
        hw0 = R[k, 0, 0] * hl0 + R[k, 0, 1] * hl1 + R[k, 0, 2] * hl2
        hw1 = R[k, 1, 0] * hl0 + R[k, 1, 1] * hl1 + R[k, 1, 2] * hl2
        hw2 = R[k, 2, 0] * hl0 + R[k, 2, 1] * hl1 + R[k, 2, 2] * hl2
        I[k, 0] = m
        I[k, 1] = hw0 + m * p0
        I[k, 2] = hw1 + m * p1
        I[k, 3] = hw2 + m * p2
        # T = R L (rows of R times the symmetric L)
        t00 = R[k, 0, 0] * Lxx + R[k, 0, 1] * Lxy + R[k, 0, 2] * Lxz
        t01 = R[k, 0, 0] * Lxy + R[k, 0, 1] * Lyy + R[k, 0, 2] * Lyz
        t02 = R[k, 0, 0] * Lxz + R[k, 0, 1] * Lyz + R[k, 0, 2] * Lzz
        t10 = R[k, 1, 0] * Lxx + R[k, 1, 1] * Lxy + R[k, 1, 2] * Lxz
        t11 = R[k, 1, 0] * Lxy + R[k, 1, 1] * Lyy + R[k, 1, 2] * Lyz
        t12 = R[k, 1, 0] * Lxz + R[k, 1, 1] * Lyz + R[k, 1, 2] * Lzz
        t20 = R[k, 2, 0] * Lxx + R[k, 2, 1] * Lxy + R[k, 2, 2] * Lxz
        t21 = R[k, 2, 0] * Lxy + R[k, 2, 1] * Lyy + R[k, 2, 2] * Lyz
        t22 = R[k, 2, 0] * Lxz + R[k, 2, 1] * Lyz + R[k, 2, 2] * Lzz
        pp = p0 * p0 + p1 * p1 + p2 * p2
        ph = 2.0 * (p0 * hw0 + p1 * hw1 + p2 * hw2)
        # (T R^T)_ij = sum_m T_im R_jm, plus the shift terms
        I[k, 4] = (t00 * R[k, 0, 0] + t01 * R[k, 0, 1] + t02 * R[k, 0, 2]
                   + m * (pp - p0 * p0) + ph - 2.0 * p0 * hw0)
        I[k, 5] = (t00 * R[k, 1, 0] + t01 * R[k, 1, 1] + t02 * R[k, 1, 2]
                   - m * p0 * p1 - p0 * hw1 - hw0 * p1)
        I[k, 6] = (t10 * R[k, 1, 0] + t11 * R[k, 1, 1] + t12 * R[k, 1, 2]
                   + m * (pp - p1 * p1) + ph - 2.0 * p1 * hw1)
        I[k, 7] = (t00 * R[k, 2, 0] + t01 * R[k, 2, 1] + t02 * R[k, 2, 2]
                   - m * p0 * p2 - p0 * hw2 - hw0 * p2)
        I[k, 8] = (t10 * R[k, 2, 0] + t11 * R[k, 2, 1] + t12 * R[k, 2, 2]
                   - m * p1 * p2 - p1 * hw2 - hw1 * p2)
        I[k, 9] = (t20 * R[k, 2, 0] + t21 * R[k, 2, 1] + t22 * R[k, 2, 2]
                   + m * (pp - p2 * p2) + ph - 2.0 * p2 * hw2)


@kernel
def composite(d, I, Ic):
    """Composite inertias ``Ic[k] = sum of I over the subtree of k``."""
    n = d.parent.shape[0]
    for k in range(n):
        for c in range(10):
            Ic[k, c] = I[k, c]
    for k in range(n - 1, -1, -1):
        par = d.parent[k]
        if par >= 0:
            for c in range(10):
                Ic[par, c] += Ic[k, c]


# --------------------------------------------------------------------------- dynamics


@kernel
def mass_matrix(d, w, q, rho, M):
    """M(q; rho) by the composite rigid-body algorithm, written into ``M`` (n, n)."""
    kinematics(d, w, q)
    world_inertias(d, w, rho, w.I)
    composite(d, w.I, w.Ic)
    _crba_from_composites(d, w, M)


@kernel
def _crba_from_composites(d, w, M):
    n = M.shape[0]
    for i in range(n):
        for j in range(n):
            M[i, j] = 0.0
    for i in range(n):
        _iapply(w.Ic, i, w.S, i, w.F, 0)
        j = i
        while j >= 0:
            x = _dot6(w.S, j, w.F, 0)
            M[j, i] = x
            M[i, j] = x
            j = d.parent[j]


@kernel
def gravity_torque(d, w, q, rho, N):
    """N(q; rho) = S_i^T I^c_i (0, -g), written into ``N`` (n,)."""
    kinematics(d, w, q)
    world_inertias(d, w, rho, w.I)
    composite(d, w.I, w.Ic)
    _gravity_from_composites(d, w, N)


@kernel
def _gravity_from_composites(d, w, N):
    n = N.shape[0]
    g0 = d.gravity[0]
    g1 = d.gravity[1]
    g2 = d.gravity[2]
    Ic, S = w.Ic, w.S
    for i in range(n):
        m = Ic[i, 0]
        h0 = Ic[i, 1]
        h1 = Ic[i, 2]
        h2 = Ic[i, 3]
        # I^c (0, -g) = (h x (-g), -m g)
        n0 = -(h1 * g2 - h2 * g1)
        n1 = -(h2 * g0 - h0 * g2)
        n2 = -(h0 * g1 - h1 * g0)
        N[i] = (S[i, 0] * n0 + S[i, 1] * n1 + S[i, 2] * n2
                - m * (S[i, 3] * g0 + S[i, 4] * g1 + S[i, 5] * g2))


@kernel
def coriolis_matrix(d, w, q, dq, rho, C):
    """The Christoffel-consistent C(q, dq; rho) (module docstring), written into ``C``."""
    kinematics(d, w, q)
    world_inertias(d, w, rho, w.I)
    composite(d, w.I, w.Ic)
    _coriolis_from_composites(d, w, dq, C)


@kernel
def _coriolis_from_composites(d, w, dq, C):
    n = dq.shape[0]
    S, V, Sd, I, Id, Hm, F = w.S, w.V, w.Sd, w.I, w.Id, w.Hm, w.F
    velocities(d, S, dq, V)
    for k in range(n):
        _mcross_into(V, k, S, k, Sd, k)
        # momentum I_k v_k and the inertia's rate I_k' = (v x*) I_k - I_k (v x), itself a
        # spatial inertia (0, h', I_O'): h' = m u + w x h,
        # I_O' = 2 (h.u) 1 - u h^T - h u^T + [w]x I_O - I_O [w]x
        _iapply(I, k, V, k, Hm, k)
        m = I[k, 0]
        h0 = I[k, 1]
        h1 = I[k, 2]
        h2 = I[k, 3]
        w0 = V[k, 0]
        w1 = V[k, 1]
        w2 = V[k, 2]
        u0 = V[k, 3]
        u1 = V[k, 4]
        u2 = V[k, 5]
        Ixx = I[k, 4]
        Ixy = I[k, 5]
        Iyy = I[k, 6]
        Ixz = I[k, 7]
        Iyz = I[k, 8]
        Izz = I[k, 9]
        # A = [w]x I (rows: -w2 I_1 + w1 I_2, w2 I_0 - w0 I_2, -w1 I_0 + w0 I_1)
        a00 = -w2 * Ixy + w1 * Ixz
        a01 = -w2 * Iyy + w1 * Iyz
        a02 = -w2 * Iyz + w1 * Izz
        a10 = w2 * Ixx - w0 * Ixz
        a11 = w2 * Ixy - w0 * Iyz
        a12 = w2 * Ixz - w0 * Izz
        a20 = -w1 * Ixx + w0 * Ixy
        a21 = -w1 * Ixy + w0 * Iyy
        a22 = -w1 * Ixz + w0 * Iyz
        hu2 = 2.0 * (h0 * u0 + h1 * u1 + h2 * u2)
        Id[k, 0] = 0.0
        Id[k, 1] = m * u0 + w1 * h2 - w2 * h1
        Id[k, 2] = m * u1 + w2 * h0 - w0 * h2
        Id[k, 3] = m * u2 + w0 * h1 - w1 * h0
        Id[k, 4] = hu2 - 2.0 * u0 * h0 + 2.0 * a00
        Id[k, 5] = -(u0 * h1 + h0 * u1) + a01 + a10
        Id[k, 6] = hu2 - 2.0 * u1 * h1 + 2.0 * a11
        Id[k, 7] = -(u0 * h2 + h0 * u2) + a02 + a20
        Id[k, 8] = -(u1 * h2 + h1 * u2) + a12 + a21
        Id[k, 9] = hu2 - 2.0 * u2 * h2 + 2.0 * a22
    # composites over the subtrees: Ic' and the momentum
    for k in range(n - 1, -1, -1):
        par = d.parent[k]
        if par >= 0:
            for c in range(10):
                Id[par, c] += Id[k, c]
            for r in range(6):
                Hm[par, r] += Hm[k, r]
    for i in range(n):
        for j in range(n):
            C[i, j] = 0.0
    Ic = w.Ic
    for i in range(n):
        # B^c_i = 1/2 Ic_i' + 1/2 (hc_i) bar-x*, so B^c_i S_i = 1/2 Ic_i' S_i + 1/2 S_i x* hc_i
        # and B^cT_i S_i = 1/2 Ic_i' S_i - 1/2 S_i x* hc_i.
        # F[0] = Ic_i Sd_i + B^c_i S_i; F[1] = Ic_i S_i; F[2] = B^cT_i S_i
        _iapply(Ic, i, Sd, i, F, 0)
        _iapply(Ic, i, S, i, F, 1)
        _iapply(Id, i, S, i, F, 2)
        for r in range(6):
            F[2, r] *= 0.5
            F[0, r] += F[2, r]
        _fcross_add(S, i, Hm, i, 0.5, F, 0)
        _fcross_add(S, i, Hm, i, -0.5, F, 2)
        j = i
        while j >= 0:
            C[j, i] = _dot6(S, j, F, 0)
            if j != i:
                C[i, j] = _dot6(Sd, j, F, 1) + _dot6(S, j, F, 2)
            j = d.parent[j]


@kernel
def rnea(d, w, q, dq, ddq, rho, tau):
    """Inverse dynamics ``tau = M ddq + C dq + N`` (recursive Newton-Euler)."""
    kinematics(d, w, q)
    world_inertias(d, w, rho, w.I)
    _rnea_core(d, w, dq, ddq, True, tau)


@kernel
def _rnea_core(d, w, dq, ddq, with_acc, tau):
    n = dq.shape[0]
    S, V, Sd, A, I, Fb, F = w.S, w.V, w.Sd, w.A, w.I, w.Fb, w.F
    velocities(d, S, dq, V)
    g0 = d.gravity[0]
    g1 = d.gravity[1]
    g2 = d.gravity[2]
    for k in range(n):
        _mcross_into(V, k, S, k, Sd, k)
        par = d.parent[k]
        ak = ddq[k] if with_acc else 0.0
        for r in range(6):
            base = A[par, r] if par >= 0 else 0.0
            if par < 0 and r >= 3:
                base = -d.gravity[r - 3]
            A[k, r] = base + Sd[k, r] * dq[k] + S[k, r] * ak
        _iapply(I, k, A, k, Fb, k)
        _iapply(I, k, V, k, F, 0)
        _fcross_add(V, k, F, 0, 1.0, Fb, k)
    for k in range(n - 1, -1, -1):
        tau[k] = _dot6(S, k, Fb, k)
        par = d.parent[k]
        if par >= 0:
            for r in range(6):
                Fb[par, r] += Fb[k, r]


@kernel
def bias_torque(d, w, q, dq, rho, h):
    """``h = C(q, dq) dq + N(q)`` (RNEA at zero acceleration)."""
    kinematics(d, w, q)
    world_inertias(d, w, rho, w.I)
    _rnea_core(d, w, dq, dq, False, h)


# --------------------------------------------------------------------------- regressor


@kernel
def _local_motion(R, P, k, X, j, out, o):
    """World motion ``X[j]`` in body ``k``'s frame: ``(R^T w, R^T (u + w x p))``."""
    w0 = X[j, 0]
    w1 = X[j, 1]
    w2 = X[j, 2]
    p0 = P[k, 0]
    p1 = P[k, 1]
    p2 = P[k, 2]
    u0 = X[j, 3] + w1 * p2 - w2 * p1
    u1 = X[j, 4] + w2 * p0 - w0 * p2
    u2 = X[j, 5] + w0 * p1 - w1 * p0
    for i in range(3):
        out[o, i] = R[k, 0, i] * w0 + R[k, 1, i] * w1 + R[k, 2, i] * w2
        out[o, 3 + i] = R[k, 0, i] * u0 + R[k, 1, i] * u1 + R[k, 2, i] * u2


@kernel
def _add_A(G, c, X, j):
    """``G += c A(X[j])``: ``A(m) pi = I(pi) m`` for the 10 parameters of one body in its
    own frame, ``(I_o w + h x u, m u - h x w)`` (6 x 10)."""
    w0 = c * X[j, 0]
    w1 = c * X[j, 1]
    w2 = c * X[j, 2]
    u0 = c * X[j, 3]
    u1 = c * X[j, 4]
    u2 = c * X[j, 5]
    # mass: (0, u)
    G[3, 0] += u0
    G[4, 0] += u1
    G[5, 0] += u2
    # h_x, h_y, h_z: n = e x u, f = w x e
    G[1, 1] -= u2
    G[2, 1] += u1
    G[4, 1] += w2
    G[5, 1] -= w1
    G[0, 2] += u2
    G[2, 2] -= u0
    G[3, 2] -= w2
    G[5, 2] += w0
    G[0, 3] -= u1
    G[1, 3] += u0
    G[3, 3] += w1
    G[4, 3] -= w0
    # Ixx, Ixy, Iyy, Ixz, Iyz, Izz
    G[0, 4] += w0
    G[0, 5] += w1
    G[1, 5] += w0
    G[1, 6] += w1
    G[0, 7] += w2
    G[2, 7] += w0
    G[1, 8] += w2
    G[2, 8] += w1
    G[2, 9] += w2


@kernel
def _icol(G, H, col, p, q, a, c):
    """Column ``col`` (inertia entry (p, q)) of ``1/2 [(v x*) A(w) + (w x*) A(v)]``, whose
    torque rows are ``1/2 [a x (E c) + c x (E a)]`` (``E`` the entry's symmetric basis
    matrix, ``a, c`` the angular velocities; ``H[r, p] = (a x e_p)_r``,
    ``H[r, 3 + p] = (c x e_p)_r``)."""
    for r in range(3):
        t = H[r, p] * c[q] + H[r, 3 + p] * a[q]
        if p != q:
            t += H[r, q] * c[p] + H[r, 3 + q] * a[p]
        G[r, col] += 0.5 * t


@kernel
def _add_sym_crf_A(G, H, L, iv, iw):
    """``G += 1/2 [(v x*) A(w) + (w x*) A(v)]`` for ``v = L[iv] = (a, b)``,
    ``w = L[iw] = (c, e)``, in closed form (vector triple products; the terms in the unit
    vector of an h column cancel in the torque rows):

    - mass column: ``(0, 1/2 (a x e + c x b))``;
    - h_j columns: ``(1/2 (a e_j - e a_j + c b_j - b c_j), 1/2 (c a_j + a c_j) - (a.c) 1_j)``;
    - inertia columns: :func:`_icol`.
    """
    a0 = L[iv, 0]
    a1 = L[iv, 1]
    a2 = L[iv, 2]
    b0 = L[iv, 3]
    b1 = L[iv, 4]
    b2 = L[iv, 5]
    c0 = L[iw, 0]
    c1 = L[iw, 1]
    c2 = L[iw, 2]
    e0 = L[iw, 3]
    e1 = L[iw, 4]
    e2 = L[iw, 5]
    G[3, 0] += 0.5 * (a1 * e2 - a2 * e1 + c1 * b2 - c2 * b1)
    G[4, 0] += 0.5 * (a2 * e0 - a0 * e2 + c2 * b0 - c0 * b2)
    G[5, 0] += 0.5 * (a0 * e1 - a1 * e0 + c0 * b1 - c1 * b0)
    ac = a0 * c0 + a1 * c1 + a2 * c2
    for j in range(3):
        aj = L[iv, j]
        bj = L[iv, 3 + j]
        cj = L[iw, j]
        ej = L[iw, 3 + j]
        G[0, 1 + j] += 0.5 * (a0 * ej - e0 * aj + c0 * bj - b0 * cj)
        G[1, 1 + j] += 0.5 * (a1 * ej - e1 * aj + c1 * bj - b1 * cj)
        G[2, 1 + j] += 0.5 * (a2 * ej - e2 * aj + c2 * bj - b2 * cj)
        G[3, 1 + j] += 0.5 * (c0 * aj + a0 * cj)
        G[4, 1 + j] += 0.5 * (c1 * aj + a1 * cj)
        G[5, 1 + j] += 0.5 * (c2 * aj + a2 * cj)
        G[3 + j, 1 + j] -= ac
    # x x e_0 = (0, x2, -x1), x x e_1 = (-x2, 0, x0), x x e_2 = (x1, -x0, 0)
    H[0, 0] = 0.0
    H[1, 0] = a2
    H[2, 0] = -a1
    H[0, 1] = -a2
    H[1, 1] = 0.0
    H[2, 1] = a0
    H[0, 2] = a1
    H[1, 2] = -a0
    H[2, 2] = 0.0
    H[0, 3] = 0.0
    H[1, 3] = c2
    H[2, 3] = -c1
    H[0, 4] = -c2
    H[1, 4] = 0.0
    H[2, 4] = c0
    H[0, 5] = c1
    H[1, 5] = -c0
    H[2, 5] = 0.0
    a = H[3]
    c = H[4]
    a[0] = a0
    a[1] = a1
    a[2] = a2
    c[0] = c0
    c[1] = c1
    c[2] = c2
    _icol(G, H, 4, 0, 0, a, c)
    _icol(G, H, 5, 0, 1, a, c)
    _icol(G, H, 6, 1, 1, a, c)
    _icol(G, H, 7, 0, 2, a, c)
    _icol(G, H, 8, 1, 2, a, c)
    _icol(G, H, 9, 2, 2, a, c)


@kernel
def regressor_full(d, w, q, dq, v, a, Y):
    """Slotine-Li regressor ``Y(q, dq, v, a)``, ``Y rho = M a + C(q, dq) v + N``, shape
    (n, 10 n), by the direct recursion of the module docstring."""
    n = q.shape[0]
    kinematics(d, w, q)
    S, V, W, Sd, A, R, P = w.S, w.V, w.W, w.Sd, w.A, w.R, w.P
    L, G, H = w.Lm, w.G, w.H
    velocities(d, S, dq, V)
    velocities(d, S, v, W)
    for i in range(n):
        for c in range(Y.shape[1]):
            Y[i, c] = 0.0
    for k in range(n):
        _mcross_into(V, k, S, k, Sd, k)
        par = d.parent[k]
        for r in range(6):
            base = A[par, r] if par >= 0 else 0.0
            if par < 0 and r >= 3:
                base = -d.gravity[r - 3]
            A[k, r] = base + Sd[k, r] * v[k] + S[k, r] * a[k]
        # local v_k, w_k, alpha_k - 1/2 v_k x w_k  (rows 0, 1, 2 of L)
        _local_motion(R, P, k, V, k, L, 0)
        _local_motion(R, P, k, W, k, L, 1)
        _local_motion(R, P, k, A, k, L, 2)
        _mcross_into(L, 0, L, 1, L, 3)
        for r in range(6):
            L[2, r] -= 0.5 * L[3, r]
        for r in range(6):
            for col in range(10):
                G[r, col] = 0.0
        _add_A(G, 1.0, L, 2)
        _add_sym_crf_A(G, H, L, 0, 1)
        b = 10 * k
        i = k
        while i >= 0:
            _local_motion(R, P, k, S, i, L, 4)
            for col in range(10):
                Y[i, b + col] = (L[4, 0] * G[0, col] + L[4, 1] * G[1, col]
                                 + L[4, 2] * G[2, col] + L[4, 3] * G[3, col]
                                 + L[4, 4] * G[4, col] + L[4, 5] * G[5, col])
            i = d.parent[i]


# --------------------------------------------------------------------------- frames


@kernel
def frame_pose(d, w, q, joint, Rf, pf, Rout, pout):
    """World placement of a frame fixed at ``(Rf, pf)`` in body ``joint``'s frame."""
    kinematics(d, w, q)
    R, P = w.R, w.P
    for i in range(3):
        pout[i] = P[joint, i] + R[joint, i, 0] * pf[0] + R[joint, i, 1] * pf[1] + R[joint, i, 2] * pf[2]
        for j in range(3):
            Rout[i, j] = R[joint, i, 0] * Rf[0, j] + R[joint, i, 1] * Rf[1, j] + R[joint, i, 2] * Rf[2, j]


@kernel
def frame_jacobian(d, w, q, joint, Rf, pf, local, J):
    """Jacobian (6, n) of a frame fixed at ``(Rf, pf)`` in body ``joint``'s frame, rows
    (linear velocity of the frame's origin, angular velocity) as Pinocchio orders them;
    in world axes (``local`` False: Pinocchio's LOCAL_WORLD_ALIGNED) or in the frame's
    own axes (``local`` True: LOCAL). Columns of joints not supporting the frame are 0."""
    n = q.shape[0]
    frame_pose(d, w, q, joint, Rf, pf, w.Rf, w.pf)
    S = w.S
    x0 = w.pf[0]
    x1 = w.pf[1]
    x2 = w.pf[2]
    for r in range(6):
        for c in range(n):
            J[r, c] = 0.0
    j = joint
    while j >= 0:
        # velocity of the frame origin x: u + w x x
        l0 = S[j, 3] + S[j, 1] * x2 - S[j, 2] * x1
        l1 = S[j, 4] + S[j, 2] * x0 - S[j, 0] * x2
        l2 = S[j, 5] + S[j, 0] * x1 - S[j, 1] * x0
        if local:
            for i in range(3):
                J[i, j] = w.Rf[0, i] * l0 + w.Rf[1, i] * l1 + w.Rf[2, i] * l2
                J[3 + i, j] = w.Rf[0, i] * S[j, 0] + w.Rf[1, i] * S[j, 1] + w.Rf[2, i] * S[j, 2]
        else:
            J[0, j] = l0
            J[1, j] = l1
            J[2, j] = l2
            J[3, j] = S[j, 0]
            J[4, j] = S[j, 1]
            J[5, j] = S[j, 2]
        j = d.parent[j]


# --------------------------------------------------------------------------- forward dynamics


@kernel
def forward_dynamics(d, w, q, dq, tau, rho, ddq):
    """``ddq = M^{-1} (tau - C dq - N)`` by CRBA, RNEA bias and a Cholesky solve. False when
    M is not positive definite (``ddq`` then not valid)."""
    n = q.shape[0]
    kinematics(d, w, q)
    world_inertias(d, w, rho, w.I)
    composite(d, w.I, w.Ic)
    _crba_from_composites(d, w, w.M)
    _rnea_core(d, w, dq, dq, False, w.h)
    for i in range(n):
        w.h[i] = tau[i] - w.h[i]
    return cholesky_solve_into(w.M, w.h, ddq, w.Lc)


@kernel
def dynamics(d, w, q, dq, rho, M, C, N):
    """M, C and N at ``(q, dq; rho)`` with one kinematics pass."""
    kinematics(d, w, q)
    world_inertias(d, w, rho, w.I)
    composite(d, w.I, w.Ic)
    _crba_from_composites(d, w, M)
    _gravity_from_composites(d, w, N)
    _coriolis_from_composites(d, w, dq, C)


# --------------------------------------------------------------------------- ModelFns (full)


def cm_mass(d, w, q, rho, M):
    mass_matrix(d, w, q, rho, M)


def cm_coriolis(d, w, q, dq, rho, C):
    coriolis_matrix(d, w, q, dq, rho, C)


def cm_gravity(d, w, q, rho, N):
    gravity_torque(d, w, q, rho, N)


def cm_bias(d, w, q, dq, rho, h):
    bias_torque(d, w, q, dq, rho, h)


def cm_regressor(d, w, q, dq, v, a, Y):
    regressor_full(d, w, q, dq, v, a, Y)


# --------------------------------------------------------------------------- ModelFns (base)
# rho_b -> the full vector with rho_b at the base indices and zeros elsewhere (linear and
# exact: Y_b rho_b = Y (P rho_b), so M, C, N at P rho_b are those of Y_b rho_b).


@kernel
def scatter_base(d, rho_b, rho):
    for c in range(rho.shape[0]):
        rho[c] = 0.0
    for c in range(rho_b.shape[0]):
        rho[d.base[c]] = rho_b[c]


@kernel
def forward_dynamics_base(d, w, q, dq, tau, rho_b, ddq):
    """:func:`forward_dynamics` at a base-parameter vector (``d`` a base record)."""
    scatter_base(d, rho_b, w.rho)
    return forward_dynamics(d, w, q, dq, tau, w.rho, ddq)


def cmb_mass(d, w, q, rho, M):
    scatter_base(d, rho, w.rho)
    mass_matrix(d, w, q, w.rho, M)


def cmb_coriolis(d, w, q, dq, rho, C):
    scatter_base(d, rho, w.rho)
    coriolis_matrix(d, w, q, dq, w.rho, C)


def cmb_gravity(d, w, q, rho, N):
    scatter_base(d, rho, w.rho)
    gravity_torque(d, w, q, w.rho, N)


def cmb_bias(d, w, q, dq, rho, h):
    scatter_base(d, rho, w.rho)
    bias_torque(d, w, q, dq, w.rho, h)


def cmb_regressor(d, w, q, dq, v, a, Y):
    regressor_full(d, w, q, dq, v, a, w.Yf)
    n = q.shape[0]
    for i in range(n):
        for c in range(Y.shape[1]):
            Y[i, c] = w.Yf[i, d.base[c]]
