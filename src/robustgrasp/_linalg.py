"""The small-matrix kit: closed-form and pivoted solves of tiny systems, batched, NaN-free.

The engine solves many tiny systems (supports G_S of the grasp matrix, LP bases): r x r with
r = 3 (planar) or 6 (spatial), bases of m or m + 1 null-space coordinates. Two layouts:

* **batch-last** (structure-of-arrays, ``(n, n, *batch)``, the synthesis kernels): the entries of
  a matrix are separate arrays over the batch, so every solve is a few fused elementwise
  operations; closed-form adjugate / determinant for n <= 4 (:func:`adjugate_lists`), unrolled
  Gaussian elimination with partial pivoting for larger n (:func:`eliminate`).
* **batch-leading** (``(*batch, n, n)``, the one-grasp engine under ``jax.vmap``):
  :func:`det_lead`, :func:`inv_lead`, :func:`hadamard_ratio`, :func:`safe_solve_lead`.

Singularity is decided by the *Hadamard ratio* |det M| / prod_j ||m_j|| (in [0, 1], invariant to
scaling any column or row) against :func:`robustgrasp._numerics.singular_tol`, never by |det M|,
which depends on the units. Singular matrices are handled with a double where (a safe operand in
the forward pass, a zero result), so values and gradients stay finite.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ._numerics import singular_tol

__all__ = [
    "det2", "adjugate_lists", "eliminate", "gauss_det", "gauss_solve", "hadamard_last",
    "safe_inverse_last", "safe_solve_last", "esum", "cross_lists", "det3", "det_lead",
    "inv_lead", "hadamard_ratio", "safe_solve_lead",
]


# =============================================================================== batch-last
# Arrays are (n, n, *batch): structure first, batch last.


def det2(a, b, c, d):
    return a * d - b * c


def adjugate_lists(M):
    """(adj as nested lists [[(...)]], det (...)) for n <= 4 in closed form (M^-1 = adj / det).

    Lists, not stacked arrays, so that XLA fuses each entry's arithmetic with its consumer.
    """
    n = M.shape[0]
    if n == 0:  # the empty matrix (an LP without variables): det 1, nothing to invert
        return [], jnp.ones(M.shape[2:], M.dtype)
    a = [[M[i, j] for j in range(n)] for i in range(n)]
    if n == 1:
        return [[jnp.ones_like(a[0][0])]], a[0][0]
    if n == 2:
        return [[a[1][1], -a[0][1]], [-a[1][0], a[0][0]]], det2(a[0][0], a[0][1], a[1][0],
                                                                  a[1][1])
    if n == 3:
        def cof(i, j):  # cofactor C_ij; adj = C^T
            r = [x for x in range(3) if x != i]
            c = [x for x in range(3) if x != j]
            sgn = 1.0 if (i + j) % 2 == 0 else -1.0
            return sgn * det2(a[r[0]][c[0]], a[r[0]][c[1]], a[r[1]][c[0]], a[r[1]][c[1]])

        C = [[cof(i, j) for j in range(3)] for i in range(3)]
        det = a[0][0] * C[0][0] + a[0][1] * C[0][1] + a[0][2] * C[0][2]
        return [[C[j][i] for j in range(3)] for i in range(3)], det

    def m2(r0, r1, i, j):
        return a[r0][i] * a[r1][j] - a[r0][j] * a[r1][i]

    s0, s1, s2 = m2(0, 1, 0, 1), m2(0, 1, 0, 2), m2(0, 1, 0, 3)
    s3, s4, s5 = m2(0, 1, 1, 2), m2(0, 1, 1, 3), m2(0, 1, 2, 3)
    c0, c1, c2 = m2(2, 3, 0, 1), m2(2, 3, 0, 2), m2(2, 3, 0, 3)
    c3, c4, c5 = m2(2, 3, 1, 2), m2(2, 3, 1, 3), m2(2, 3, 2, 3)
    det = s0 * c5 - s1 * c4 + s2 * c3 + s3 * c2 - s4 * c1 + s5 * c0
    adj = [
        [a[1][1] * c5 - a[1][2] * c4 + a[1][3] * c3, -a[0][1] * c5 + a[0][2] * c4 - a[0][3] * c3,
         a[3][1] * s5 - a[3][2] * s4 + a[3][3] * s3, -a[2][1] * s5 + a[2][2] * s4 - a[2][3] * s3],
        [-a[1][0] * c5 + a[1][2] * c2 - a[1][3] * c1, a[0][0] * c5 - a[0][2] * c2 + a[0][3] * c1,
         -a[3][0] * s5 + a[3][2] * s2 - a[3][3] * s1, a[2][0] * s5 - a[2][2] * s2 + a[2][3] * s1],
        [a[1][0] * c4 - a[1][1] * c2 + a[1][3] * c0, -a[0][0] * c4 + a[0][1] * c2 - a[0][3] * c0,
         a[3][0] * s4 - a[3][1] * s2 + a[3][3] * s0, -a[2][0] * s4 + a[2][1] * s2 - a[2][3] * s0],
        [-a[1][0] * c3 + a[1][1] * c1 - a[1][2] * c0, a[0][0] * c3 - a[0][1] * c1 + a[0][2] * c0,
         -a[3][0] * s3 + a[3][1] * s1 - a[3][2] * s0, a[2][0] * s3 - a[2][1] * s1 + a[2][2] * s0],
    ]
    return adj, det


def eliminate(rows, n):
    """Forward elimination with partial pivoting, unrolled, on ``rows`` (n arrays (w, ...) whose
    first n entries are the matrix; w > n carries right-hand sides). Returns (rows, det)."""
    rows = list(rows)
    det = jnp.ones(rows[0].shape[1:], rows[0].dtype)
    for j in range(n):
        piv = jnp.stack([jnp.abs(rows[i][j]) for i in range(j, n)])
        p = jnp.argmax(piv, axis=0) + j
        sel = [(p == i) for i in range(j, n)]
        top = sum(jnp.where(s, rows[i], 0.0) for s, i in zip(sel, range(j, n)))
        old = rows[j]
        for s, i in zip(sel[1:], range(j + 1, n)):
            rows[i] = jnp.where(s, old, rows[i])
        rows[j] = top
        det = det * jnp.where(p == j, 1.0, -1.0) * top[j]
        pv = jnp.where(top[j] == 0, 1.0, top[j])  # a zero pivot: singular, det already 0
        for i in range(j + 1, n):
            rows[i] = rows[i] - (rows[i][j] / pv)[None] * top
    return rows, det


def gauss_det(M):
    """det of (n, n, ...) by Gaussian elimination with partial pivoting (n >= 5; no gradient)."""
    return eliminate(jax.lax.stop_gradient(M), M.shape[0])[1]


def gauss_solve(M, B):
    """X = M^{-1} B for nonsingular (n, n, ...) M and (n, q, ...) B, partial pivoting (any n)."""
    n = M.shape[0]
    aug, _ = eliminate([jnp.concatenate([M[i], B[i]], axis=0) for i in range(n)], n)
    X = [None] * n
    for i in reversed(range(n)):
        acc = aug[i][n:]
        for j in range(i + 1, n):
            acc = acc - aug[i][j][None] * X[j]
        X[i] = acc / aug[i][i][None]
    return jnp.stack(X)


def hadamard_last(M, det, axis):
    """|det| / prod of the norms of the columns (axis=0) or rows (axis=1): in [0, 1]."""
    norms = jnp.prod(jnp.sqrt(jnp.sum(jax.lax.stop_gradient(M) ** 2, axis=axis)), axis=0)
    return jnp.abs(jax.lax.stop_gradient(det)) / jnp.maximum(norms, jnp.finfo(M.dtype).tiny)


def safe_inverse_last(M, norm_axis=0, tol=None):
    """(inv (n, n, ...), ok (...), hadamard (...)): double-where on singular M (zero inverse).

    Singular: Hadamard ratio <= ``tol`` (default singular_tol of the dtype).
    """
    n = M.shape[0]
    tol = singular_tol(M.dtype) if tol is None else tol
    eye = jnp.eye(n, dtype=M.dtype).reshape((n, n) + (1,) * (M.ndim - 2))
    if n <= 4:
        # adj(M) is finite even for singular M, so one pass with a safe divisor is NaN-free
        adj, det = adjugate_lists(M)
        had = hadamard_last(M, det, norm_axis)
        ok = had > tol
        dsafe = jnp.where(ok, det, 1.0)
        inv = jnp.stack([jnp.stack([jnp.where(ok, e / dsafe, 0.0) for e in row]) for row in adj])
        return inv, ok, had
    det = gauss_det(M)
    had = hadamard_last(M, det, norm_axis)
    ok = had > tol
    Ms = jnp.where(ok, M, eye)
    inv = gauss_solve(Ms, jnp.broadcast_to(eye, M.shape))
    return jnp.where(ok, inv, 0.0), ok, had


def safe_solve_last(M, b, norm_axis=1):
    """(x (n, ...), ok): x = M^{-1} b, zero where M is (numerically) singular."""
    n = M.shape[0]
    eye = jnp.eye(n, dtype=M.dtype).reshape((n, n) + (1,) * (M.ndim - 2))
    if n <= 4:
        adj, det = adjugate_lists(M)
        ok = hadamard_last(M, det, norm_axis) > singular_tol(M.dtype)
        dsafe = jnp.where(ok, det, 1.0)
        x = [jnp.where(ok, sum(adj[i][j] * b[j] for j in range(n)) / dsafe, 0.0)
             for i in range(n)]
        return jnp.stack(x), ok
    det = gauss_det(M)
    ok = hadamard_last(M, det, norm_axis) > singular_tol(M.dtype)
    x = gauss_solve(jnp.where(ok, M, eye), b[:, None])[:, 0]
    return jnp.where(ok, x, 0.0), ok


def cross_lists(a, b):
    """a x b for 3-vectors given as lists of three arrays (entries over the batch, any shape).

    Lists, not stacked arrays, as :func:`adjugate_lists`: the rows of a 3 x 3 inverse are the
    cross products of its columns (b x c, c x a, a x b) / det, elementwise over the batch.
    """
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def esum(spec: str, x, y):
    """einsum of two operands as broadcast multiply + sum.

    ``jnp.einsum`` lowers a shared trailing batch index to a batched ``dot_general`` of tiny
    matrices, which XLA on CPU runs as thousands of separate micro-kernels (measured 20-50x
    slower here); broadcasting keeps it one fused elementwise loop over the batch.
    """
    ins, out = spec.split("->")
    a, b = ins.split(",")
    full = out + "".join(sorted(set(a + b) - set(out)))

    def expand(t, lab):
        perm = [lab.index(ch) for ch in full if ch in lab]
        t = jnp.transpose(t, perm)
        shape = [t.shape[[ch for ch in full if ch in lab].index(ch)] if ch in lab else 1
                 for ch in full]
        return t.reshape(shape)

    prod = expand(x, a) * expand(y, b)
    red = tuple(range(len(out), len(full)))
    return jnp.sum(prod, axis=red) if red else prod


# =============================================================================== batch-leading
def det3(M):
    """det of (..., 3, 3) by the triple product (columns a, b, c: a . (b x c))."""
    a, b, c = M[..., :, 0], M[..., :, 1], M[..., :, 2]
    return jnp.sum(a * jnp.cross(b, c), axis=-1)


def _to_last(M):
    nd = M.ndim
    return jnp.transpose(M, (nd - 2, nd - 1) + tuple(range(nd - 2)))


def det_lead(M):
    """det of (..., n, n): closed form for n <= 4 (triple product for n = 3), LU beyond."""
    n = M.shape[-1]
    if n == 0:
        return jnp.ones(M.shape[:-2], M.dtype)
    if n == 3:
        return det3(M)
    if n <= 4:
        return adjugate_lists(_to_last(M))[1]
    return jnp.linalg.det(M)


def inv_lead(M):
    """Inverse of nonsingular (..., n, n): closed form for n <= 4, LAPACK beyond.

    n = 3: rows (b x c, c x a, a x b) / det for columns a, b, c (XLA on CPU runs this far faster
    than a batched LU); n = 1, 2, 4: the adjugate over the determinant. No singularity guard:
    see :func:`safe_solve_lead`.
    """
    n = M.shape[-1]
    if n == 0:
        return M
    if n == 3:
        a, b, c = M[..., :, 0], M[..., :, 1], M[..., :, 2]
        rows = jnp.stack([jnp.cross(b, c), jnp.cross(c, a), jnp.cross(a, b)], axis=-2)
        return rows / det3(M)[..., None, None]
    if n <= 4:
        adj, det = adjugate_lists(_to_last(M))
        out = jnp.stack([jnp.stack([e / det for e in row], -1) for row in adj], -2)
        return out
    return jnp.linalg.inv(M)


def hadamard_ratio(M, det=None):
    """|det M| / prod_j ||m_j|| (columns) of (..., n, n), in [0, 1]; no gradient (a decision).

    Scale-free: multiplying any column by a nonzero number leaves it unchanged, so a singularity
    test on it does not depend on units. 1 for orthogonal columns, 0 for singular M. ``det``
    (...,): the determinant when the caller has it already (:func:`det_lead` otherwise).
    """
    M = jax.lax.stop_gradient(M)
    det = det_lead(M) if det is None else jax.lax.stop_gradient(det)
    norms = jnp.prod(jnp.linalg.norm(M, axis=-2), axis=-1)
    return jnp.abs(det) / jnp.maximum(norms, jnp.finfo(M.dtype).tiny)


def safe_solve_lead(A, b, tol=None, return_inverse=False):
    """x = A^{-1} b for (..., n, n) A and (..., n) b, zero where A is singular (double where).

    Singular: :func:`hadamard_ratio` <= ``tol`` (default
    :func:`robustgrasp._numerics.singular_tol` of the dtype). Returns ``(x, ok)`` or, with
    ``return_inverse``, ``(x, ok, inverse)`` (the inverse of the identity where singular).

    Examples:
        >>> import jax.numpy as jnp
        >>> from robustgrasp._linalg import safe_solve_lead
        >>> A = jnp.array([[[2.0, 0.0], [0.0, 4.0]], [[1.0, 2.0], [2.0, 4.0]]])
        >>> x, ok = safe_solve_lead(A, jnp.array([[2.0, 2.0], [1.0, 1.0]]))
        >>> x.tolist(), ok.tolist()
        ([[1.0, 0.5], [0.0, 0.0]], [True, False])
    """
    n = A.shape[-1]
    tol = singular_tol(A.dtype) if tol is None else tol
    ok = hadamard_ratio(A) > tol
    eye = jnp.eye(n, dtype=A.dtype)
    M = jnp.where(ok[..., None, None], A, eye)
    inv = inv_lead(M)
    x = jnp.where(ok[..., None], jnp.einsum("...ij,...j->...i", inv, b), 0.0)
    return (x, ok, inv) if return_inverse else (x, ok)
