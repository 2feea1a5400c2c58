"""design/kkt_ldl.c, the warm solves' KKT factorisation behind MA27's interface, against
LAPACK through numpy: the same solution and the same inertia (which Ipopt's inertia
correction relies on) on KKT-shaped matrices, on its sparse path and on its dense
Bunch-Kaufman fallback, with Ipopt's triplets (1-based, one triangle, duplicates summed)."""

from __future__ import annotations

import subprocess

import cffi
import numpy as np
import pytest

from seadrone.design.codegen import KKT_LDL_SOURCE

HARNESS = """
#include "@SRC@"
/* one analysis, factorisation and solve as Ipopt's Ma27TSolverInterface makes them */
int kkt_solve(int n_x, int n_c, int n_d, int nz, int* irn, int* jcn, const double* a,
              double pivtol, double* rhs, int* neg) {
  int icntl[30], ikeep[3 * 2000], iw1[2 * 2000], iw[8], liw = 8, la = nz, nsteps, iflag;
  int info[20], maxfrt;
  double cntl[5], ops, w[1], *values = malloc(sizeof(double) * nz);
  int n = n_x + n_c + 2 * n_d;
  sd_ldl_hint_x = n_x;
  sd_ldl_hint_c = n_c;
  sd_ldl_hint_d = n_d;
  seadrone_ma27id(icntl, cntl);
  seadrone_ma27ad(&n, &nz, irn, jcn, iw, &liw, ikeep, iw1, &nsteps, &iflag, icntl, cntl, info,
                  &ops);
  if (iflag != 0) { free(values); return iflag; }
  memcpy(values, a, sizeof(double) * nz);
  cntl[0] = pivtol;
  seadrone_ma27bd(&n, &nz, irn, jcn, values, &la, iw, &liw, ikeep, &nsteps, &maxfrt, iw1,
                  icntl, cntl, info);
  if (info[0] != 0) { free(values); return info[0]; }
  *neg = info[14];
  seadrone_ma27cd(&n, values, &la, iw, &liw, w, &maxfrt, rhs, iw1, &nsteps, icntl, info);
  free(values);
  return 0;
}
long kkt_stat(int which) { return seadrone_ldl_stats[which]; }
"""

CDEF = """
int kkt_solve(int n_x, int n_c, int n_d, int nz, int* irn, int* jcn, const double* a,
              double pivtol, double* rhs, int* neg);
long kkt_stat(int which);
"""


@pytest.fixture(scope="module")
def kkt(tmp_path_factory):
    d = tmp_path_factory.mktemp("kkt")
    (d / "h.c").write_text(HARNESS.replace("@SRC@", str(KKT_LDL_SOURCE)))
    subprocess.run(
        ["gcc", "-O1", "-fPIC", "-shared", "-o", str(d / "h.so"), str(d / "h.c"), "-lm"],
        check=True,
        capture_output=True,
    )
    ffi = cffi.FFI()
    ffi.cdef(CDEF)
    return ffi, ffi.dlopen(str(d / "h.so"))


def kkt_matrix(rng, n_x: int, n_c: int, n_d: int, curvature: str):
    """Ipopt's augmented system [W, 0, Jc', Jd'; 0, Ss, 0, -I; Jc, 0, -dc, 0; Jd, -I, 0, -dd]
    of a banded problem (multiple shooting: each row couples neighbouring variables)."""
    n = n_x + n_d + n_c + n_d
    a = np.zeros((n, n))
    band = 4
    for i in range(n_x):
        for j in range(max(0, i - band), i + 1):
            if j == i or rng.random() < 0.5:
                a[i, j] = a[j, i] = rng.normal()
        if curvature == "convex":
            a[i, i] = abs(a[i, i]) + band * 2.0
        elif curvature == "zero":
            a[i, i] = 0.0 if i % 3 == 0 else abs(a[i, i]) + band * 2.0
    for k in range(n_d):  # slacks: a positive barrier diagonal, from tiny to large
        a[n_x + k, n_x + k] = 10.0 ** rng.uniform(-9, 3)
    rows = [(n_x + n_d + r, r) for r in range(n_c)] + [
        (n_x + n_d + n_c + r, n_c + r) for r in range(n_d)
    ]
    for row, r in rows:  # each row: its own variable plus neighbours (full row rank)
        centre = min(n_x - 1, (r * n_x) // (n_c + n_d))
        a[row, centre] = a[centre, row] = 1.0 + rng.random()
        for j in range(max(0, centre - 3), min(n_x, centre + 4)):
            if j != centre and rng.random() < 0.5:
                a[row, j] = a[j, row] = rng.normal()
    for k in range(n_d):
        a[n_x + n_d + n_c + k, n_x + k] = a[n_x + k, n_x + n_d + n_c + k] = -1.0
    return a, (n_x, n_c, n_d)


def triplets(rng, a):
    """One triangle, either orientation, 1-based, some entries split into two duplicates."""
    i, j = np.nonzero(np.tril(a))
    # the multiplier rows' diagonal is in the structure even when it is 0 (-dc), as Ipopt's
    n = a.shape[0]
    diag = set(zip(i[i == j], j[i == j], strict=True))
    extra = [(k, k) for k in range(n) if (k, k) not in diag]
    i = np.concatenate([i, [e[0] for e in extra]]).astype(int)
    j = np.concatenate([j, [e[1] for e in extra]]).astype(int)
    v = a[i, j]
    swap = rng.random(len(i)) < 0.5
    irn, jcn = np.where(swap, j, i), np.where(swap, i, j)
    dup = rng.random(len(i)) < 0.2
    half = np.where(dup, v * 0.5, v)
    irn = np.concatenate([irn, irn[dup]])
    jcn = np.concatenate([jcn, jcn[dup]])
    vals = np.concatenate([half, half[dup]])
    return irn + 1, jcn + 1, vals


def solve(kkt, rng, a, split, pivtol=1e-8):
    ffi, lib = kkt
    irn, jcn, vals = triplets(rng, a)
    rhs = rng.normal(size=a.shape[0])
    x = ffi.new("double[]", rhs.tolist())
    neg = ffi.new("int*")
    rc = lib.kkt_solve(
        *split,
        len(vals),
        ffi.new("int[]", irn.tolist()),
        ffi.new("int[]", jcn.tolist()),
        ffi.new("double[]", vals.tolist()),
        pivtol,
        x,
        neg,
    )
    return rc, np.array(list(x)), rhs, neg[0]


@pytest.mark.parametrize("curvature", ["convex", "indefinite", "zero"])
@pytest.mark.parametrize("pivtol", [1e-8, 1e-6])  # 1e-6: Ipopt raised the pivot tolerance
def test_the_solution_and_inertia_are_lapacks(kkt, curvature, pivtol):
    rng = np.random.default_rng(18)
    for trial in range(12):
        n_x, n_c, n_d = 24 + trial, 10 + trial % 4, 4 + trial % 5
        a, split = kkt_matrix(rng, n_x, n_c, n_d, curvature)
        rc, x, rhs, neg = solve(kkt, rng, a, split, pivtol)
        eig = np.linalg.eigvalsh(a)
        assert rc == 0
        assert neg == int(np.sum(eig < 0)), (trial, curvature)
        np.testing.assert_allclose(a @ x, rhs, atol=1e-9 * max(1.0, np.abs(a).max()))
        np.testing.assert_allclose(x, np.linalg.solve(a, rhs), rtol=1e-7, atol=1e-9)


def test_a_zero_pivot_goes_to_the_dense_fallback_and_a_convex_kkt_does_not(kkt):
    ffi, lib = kkt
    rng = np.random.default_rng(7)
    dense_before, sparse_before = lib.kkt_stat(1), lib.kkt_stat(0)
    a, split = kkt_matrix(rng, 30, 12, 6, "convex")
    assert solve(kkt, rng, a, split)[0] == 0
    assert lib.kkt_stat(0) == sparse_before + 1 and lib.kkt_stat(1) == dense_before
    a, split = kkt_matrix(rng, 30, 12, 6, "zero")
    rc, x, rhs, _ = solve(kkt, rng, a, split)
    assert rc == 0 and lib.kkt_stat(1) == dense_before + 1
    np.testing.assert_allclose(a @ x, rhs, atol=1e-9)


def test_a_singular_matrix_is_reported_as_ma27s_singular(kkt):
    rng = np.random.default_rng(3)
    a, split = kkt_matrix(rng, 20, 8, 3, "convex")
    a[20 + 3 + 2, :] = a[20 + 3 + 1, :]  # two equal equality rows
    a[:, 20 + 3 + 2] = a[:, 20 + 3 + 1]
    assert solve(kkt, rng, a, split)[0] == -5


def test_the_analysis_is_kept_for_the_same_structure(kkt):
    ffi, lib = kkt
    rng = np.random.default_rng(5)
    a, split = kkt_matrix(rng, 26, 9, 4, "convex")
    made, reused = lib.kkt_stat(3), lib.kkt_stat(4)
    irn, jcn, vals = triplets(np.random.default_rng(1), a)
    for scale in (1.0, 2.0):
        x = ffi.new("double[]", [1.0] * a.shape[0])
        rc = lib.kkt_solve(
            *split, len(vals), ffi.new("int[]", irn.tolist()),
            ffi.new("int[]", jcn.tolist()), ffi.new("double[]", (vals * scale).tolist()),
            1e-8, x, ffi.new("int*"),
        )  # fmt: skip
        assert rc == 0
        np.testing.assert_allclose(np.array(list(x)), np.linalg.solve(a * scale, np.ones(len(a))))
    assert lib.kkt_stat(3) == made + 1 and lib.kkt_stat(4) == reused + 1
