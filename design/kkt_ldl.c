/* ---- seadrone: a sparse LDL^T for Ipopt's KKT systems behind MA27's interface (issue 18) ----
   Ipopt factorises its augmented system [W + Sx + dw, 0, Jc', Jd'; 0, Ss + dw, 0, -I;
   Jc, 0, -dc, 0; Jd, -I, 0, -dd] at every iteration and solves with it two or three times.
   MUMPS does that for any matrix, and on this small (~350 rows), banded one its set-up per call
   (analysis, memory estimates, its SELECT CASEs on every call) costs more than the arithmetic.
   This is what the warm solves use instead, through the four routines of HSL MA27's interface
   (ma27id/ad/bd/cd; Ipopt's Ma27TSolverInterface calls them, Ipopt's own option handling,
   inertia correction and iterative refinement unchanged), registered with Ipopt by function
   pointer (3.11: LSL_setMA27; 3.14: Ma27TSolverInterface::SetFunctions): no HSL code, no
   library loaded.

   - Analysis (ma27ad): the symbolic factorisation is made once per matrix structure and kept
     (keyed by the triplets; Ipopt redoes the analysis on every IpoptSolve). Ordering:
     minimum degree, a multiplier row only once the primal rows it couples to are gone (so
     its pivot is a Schur complement, not the bare -dc = 0 of an equality row; below).
   - Numeric (ma27bd): up-looking LDL^T along the elimination tree (T. A. Davis's LDL
     algorithm), 1x1 pivots in that fixed order. The count of negative pivots is the
     inertia Ipopt asks for (Sylvester's law holds for any order with nonzero pivots).
   - A pivot that is zero or not finite relative to its row (|d| <= 1e-13 max |a_kj|), or a
     raised pivot tolerance (Ipopt calls IncreaseQuality when its residual test fails),
     falls back to a dense Bunch-Kaufman LDL^T (1x1 and 2x2 pivots, the inertia from the
     blocks) for that factorisation: slower, never wrong where MA27 would pivot.
   - Singular (no acceptable pivot): IFLAG -5, which Ipopt treats as MA27's singular.
   Counters (seadrone_ldl_stats) say how many factorisations took which path. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#define SD_LDL_CONTEXTS 8
#define SD_LDL_MAGIC 0x5eadd1
struct sd_ldl {
  int in_use;
  int gen;
  unsigned long last_used;
  int n, nz, n_primal;
  int *key;               /* irn then jcn, as given (2 nz): the structure this is for */
  int *perm, *pinv;       /* new -> old, old -> new (0-based) */
  int *ap, *ai, nnz_a;    /* upper triangle of P A P' by columns (row <= column) */
  int *map;               /* triplet -> its entry in ax */
  int *lp, *parent, *lnz, *li, nnz_l;
  int *flag, *pattern;
  double *ax, *lx, *d, *y, *rowmax;
  /* dense fallback (allocated when first needed) */
  int dense;              /* the current factorisation is the dense one */
  double *da;             /* n x n, column-major */
  int *dpiv;              /* Bunch-Kaufman interchanges (LAPACK's convention, 0-based) */
  double *dw;
};
/* The matrix Ipopt hands over, [x, s, c, d] rows, and what is factorised: each slack row s_k
   couples to nothing but its own row d_k (an entry -1), so the pair (s_k, d_k) is eliminated
   in closed form first and the LDL^T factorises the rest, R = rows [x, c, d]. The pair's
   block B = [sigma, b; b, -delta] (sigma = S_s + dw > 0, b = -1) is eliminated whichever
   way is stable: sigma >= |b|: the 1x1 pivot sigma (|l| = |b| / sigma <= 1), d_k stays in R
   with the diagonal -delta - b^2 / sigma; sigma < |b| (an inactive bound: sigma = z / s is
   tiny): the 2x2 pivot B (|det B| >= b^2), which adds sigma / (sigma delta + b^2) Jd_k' Jd_k
   to R's x block and leaves d_k's row in R as a unit row (structure kept, values not).
   Eliminating s_k alone there would put 1 / sigma into L and lose the back-substitution of
   s_k to cancellation. B's inertia is known (det B < 0: one of each sign). */
struct sd_kkt {
  int in_use, gen;
  unsigned long last_used;
  int n, nz, *key;            /* Ipopt's matrix: dimension, triplets (irn then jcn) */
  int hint_x, hint_c, hint_d; /* the split it was made for */
  int n_x, n_c, n_d;          /* rows: x, s (n_d), c, d (n_d); n_d = 0: no pairs */
  int *t_slot;                /* triplet -> R's value slot, or -1 (pair or Jd entries) */
  int *t_kind;                /* for t_slot -1: 0 sigma, 1 b, 2 delta of pair t_pair; 3 Jd */
  int *t_pair, *t_jd;         /* its pair, and for Jd entries their column slot in jd_col */
  int *jd_start, *jd_col;     /* per pair: the x columns of its d row (unique) */
  int *jd_slot;               /* per such column: R's slot of the (d_k, x) entry */
  int *cl_start, *cl_slot;    /* per pair: R's slots of the clique Jd_k' Jd_k (a <= b) */
  int d_diag_slot0;           /* R's slot of d_k's diagonal: d_diag_slot0 + k */
  int nr, nzr;                /* R: dimension, slots */
  double *rv, *jd, *sig, *bb, *del, *rr;
  unsigned char *two;         /* pair eliminated by the 2x2 pivot */
  struct sd_ldl r;
};
static struct sd_kkt sd_kkt_ctx[SD_LDL_CONTEXTS];
static unsigned long sd_ldl_clock = 0;
static int sd_ldl_gen = 0;
/* The split of the next analysis's rows, set by the caller before IpoptSolve: Ipopt's n_x
   variables, n_c equality and n_d inequality rows (-1: unknown; then no pairs, and every row
   is ordered alike). */
static int sd_ldl_hint_x = -1, sd_ldl_hint_c = -1, sd_ldl_hint_d = -1;
/* factorisations: sparse, dense fallback, singular; analyses made, analyses reused */
static long seadrone_ldl_stats[5];

static void sd_ldl_free(struct sd_ldl* c) {
  free(c->key); free(c->perm); free(c->pinv); free(c->ap); free(c->ai); free(c->map);
  free(c->lp); free(c->parent); free(c->lnz); free(c->li); free(c->flag); free(c->pattern);
  free(c->ax); free(c->lx); free(c->d); free(c->y); free(c->rowmax);
  free(c->da); free(c->dpiv); free(c->dw);
  memset(c, 0, sizeof *c);
}

/* Minimum degree on the graph of A (adjacency as bit sets), where a row past n_primal (a
   multiplier's) is eligible only once every primal row it couples to is eliminated: its
   pivot is then its Schur complement -J (W + S)^-1 J' - d over those (nonzero for a convex
   stage), never the bare -dc = 0 of an equality row; and a dynamics row waits only for its
   own stage's variables, so the order follows the stages. Writes perm (new -> old); 0 when
   out of memory. */
static int sd_ldl_order(int n, int nz, const int* irn, const int* jcn, int n_primal, int* perm) {
  int words = (n + 63) / 64, i, k, t;
  size_t cells = (size_t) n * words;
  unsigned long long* adj = calloc(cells ? cells : 1, sizeof *adj);
  unsigned long long* orig = malloc(sizeof *orig * (cells ? cells : 1));
  unsigned char* done = calloc(n ? n : 1, 1);
  int* deg = malloc(sizeof(int) * (n ? n : 1));
  int* wait = calloc(n ? n : 1, sizeof(int));  /* a multiplier row's primal rows left */
  if (!adj || !orig || !done || !deg || !wait) {
    free(adj); free(orig); free(done); free(deg); free(wait);
    return 0;
  }
  for (t = 0; t < nz; ++t) {
    int r = irn[t] - 1, c = jcn[t] - 1;
    if (r == c) continue;
    adj[(size_t) r * words + c / 64] |= 1ULL << (c % 64);
    adj[(size_t) c * words + r / 64] |= 1ULL << (r % 64);
  }
  memcpy(orig, adj, sizeof *orig * cells);
  for (i = 0; i < n; ++i) {
    int cnt = 0;
    for (k = 0; k < words; ++k) cnt += __builtin_popcountll(adj[(size_t) i * words + k]);
    deg[i] = cnt;
    if (i >= n_primal)
      for (k = 0; k < n_primal; ++k)
        wait[i] += (int) (orig[(size_t) i * words + k / 64] >> (k % 64) & 1ULL);
  }
  for (k = 0; k < n; ++k) {
    int best = -1;
    unsigned long long* av;
    for (i = 0; i < n; ++i)
      if (!done[i] && (i < n_primal || wait[i] == 0) && (best < 0 || deg[i] < deg[best])) best = i;
    if (best < 0)  /* cannot happen (the primal rows are always eligible); take any */
      for (i = 0; i < n; ++i)
        if (!done[i] && (best < 0 || deg[i] < deg[best])) best = i;
    perm[k] = best;
    done[best] = 1;
    if (best < n_primal)
      for (i = n_primal; i < n; ++i)
        wait[i] -= (int) (orig[(size_t) i * words + best / 64] >> (best % 64) & 1ULL);
    av = adj + (size_t) best * words;
    /* eliminate: its neighbours become a clique */
    for (i = 0; i < n; ++i) {
      unsigned long long* au;
      int cnt = 0;
      if (!(av[i / 64] >> (i % 64) & 1ULL)) continue;
      au = adj + (size_t) i * words;
      for (t = 0; t < words; ++t) au[t] |= av[t];
      au[i / 64] &= ~(1ULL << (i % 64));
      au[best / 64] &= ~(1ULL << (best % 64));
      for (t = 0; t < words; ++t) cnt += __builtin_popcountll(au[t]);
      deg[i] = cnt;
    }
    for (i = 0; i < n; ++i) adj[(size_t) i * words + best / 64] &= ~(1ULL << (best % 64));
  }
  free(adj); free(orig); free(done); free(deg); free(wait);
  return 1;
}

static int sd_ldl_cmp_int(const void* a, const void* b) {
  long long x = *(const long long*) a, y = *(const long long*) b;
  return x < y ? -1 : x > y;
}

/* Builds the symbolic factorisation of context c for this structure. 0 on failure. */
static int sd_ldl_analyse(struct sd_ldl* c, int n, int nz, const int* irn, const int* jcn,
                          int n_primal) {
  int t, k, i, p;
  long long* keyed;
  c->n = n; c->nz = nz;
  c->n_primal = n_primal;
  c->key = malloc(sizeof(int) * 2 * (size_t) (nz ? nz : 1));
  c->perm = malloc(sizeof(int) * n); c->pinv = malloc(sizeof(int) * n);
  c->map = malloc(sizeof(int) * (size_t) (nz ? nz : 1));
  c->ap = malloc(sizeof(int) * (n + 1));
  c->lp = malloc(sizeof(int) * (n + 1));
  c->parent = malloc(sizeof(int) * n); c->lnz = malloc(sizeof(int) * n);
  c->flag = malloc(sizeof(int) * n); c->pattern = malloc(sizeof(int) * n);
  c->d = malloc(sizeof(double) * n); c->y = calloc(n, sizeof(double));
  c->rowmax = malloc(sizeof(double) * n);
  keyed = malloc(sizeof(long long) * (size_t) (nz ? nz : 1));
  if (!c->key || !c->perm || !c->pinv || !c->map || !c->ap || !c->lp || !c->parent ||
      !c->lnz || !c->flag || !c->pattern || !c->d || !c->y || !c->rowmax || !keyed) {
    free(keyed); return 0;
  }
  memcpy(c->key, irn, sizeof(int) * nz);
  memcpy(c->key + nz, jcn, sizeof(int) * nz);
  for (t = 0; t < nz; ++t)
    if (irn[t] < 1 || irn[t] > n || jcn[t] < 1 || jcn[t] > n) { free(keyed); return 0; }
  if (!sd_ldl_order(n, nz, irn, jcn, c->n_primal, c->perm)) { free(keyed); return 0; }
  for (k = 0; k < n; ++k) c->pinv[c->perm[k]] = k;
  /* entries of the permuted upper triangle: (column, row) sorted, duplicates merged */
  for (t = 0; t < nz; ++t) {
    int r = c->pinv[irn[t] - 1], cc = c->pinv[jcn[t] - 1];
    int lo = r < cc ? r : cc, hi = r < cc ? cc : r;
    keyed[t] = ((long long) hi * n + lo) * (long long) (nz + 1) + t;
  }
  qsort(keyed, nz, sizeof *keyed, sd_ldl_cmp_int);
  c->ai = malloc(sizeof(int) * (size_t) (nz + n));
  if (!c->ai) { free(keyed); return 0; }
  c->nnz_a = 0;
  for (k = 0; k <= n; ++k) c->ap[k] = 0;
  {
    long long prev = -1;
    int col;
    for (i = 0; i < nz; ++i) {
      long long pos = keyed[i] / (nz + 1);
      int tt = (int) (keyed[i] % (nz + 1));
      if (pos != prev) {
        col = (int) (pos / n);
        c->ai[c->nnz_a] = (int) (pos % n);
        c->ap[col + 1]++;
        c->nnz_a++;
        prev = pos;
      }
      c->map[tt] = c->nnz_a - 1;
    }
    (void) col;
  }
  for (k = 0; k < n; ++k) c->ap[k + 1] += c->ap[k];
  free(keyed);
  c->ax = malloc(sizeof(double) * (size_t) (c->nnz_a ? c->nnz_a : 1));
  if (!c->ax) return 0;
  /* elimination tree and column counts of L (LDL's ldl_symbolic, on the upper triangle) */
  for (k = 0; k < n; ++k) {
    c->parent[k] = -1; c->flag[k] = k; c->lnz[k] = 0;
    for (p = c->ap[k]; p < c->ap[k + 1]; ++p) {
      i = c->ai[p];
      if (i < k) {
        for (; c->flag[i] != k; i = c->parent[i]) {
          if (c->parent[i] == -1) c->parent[i] = k;
          c->lnz[i]++;
          c->flag[i] = k;
        }
      }
    }
  }
  c->lp[0] = 0;
  for (k = 0; k < n; ++k) c->lp[k + 1] = c->lp[k] + c->lnz[k];
  c->nnz_l = c->lp[n];
  c->li = malloc(sizeof(int) * (size_t) (c->nnz_l ? c->nnz_l : 1));
  c->lx = malloc(sizeof(double) * (size_t) (c->nnz_l ? c->nnz_l : 1));
  if (!c->li || !c->lx) return 0;
  return 1;
}

/* Dense Bunch-Kaufman LDL^T of the n x n matrix in c->da (column-major, full symmetric),
   LAPACK dsytf2's lower variant. Returns the number of negative eigenvalues, or -1 when a
   pivot column is zero (singular). */
static int sd_ldl_dense_factor(struct sd_ldl* c) {
  const double alpha = (1.0 + sqrt(17.0)) / 8.0;
  int n = c->n, k = 0, neg = 0, i, j;
  double* a = c->da;
#define SD_A(r, q) a[(size_t) (q) * n + (r)]
  while (k < n) {
    int kstep = 1, kp = k, imax = k;
    double absakk = fabs(SD_A(k, k)), colmax = 0.0;
    for (i = k + 1; i < n; ++i)
      if (fabs(SD_A(i, k)) > colmax) { colmax = fabs(SD_A(i, k)); imax = i; }
    if ((absakk > colmax ? absakk : colmax) <= 1e-300 || !(absakk == absakk)) return -1;
    if (absakk < alpha * colmax) {
      double rowmax = 0.0;
      for (j = k; j < n; ++j)
        if (j != imax && fabs(SD_A(imax, j)) > rowmax) rowmax = fabs(SD_A(imax, j));
      if (absakk >= alpha * colmax * (colmax / rowmax)) kp = k;
      else if (fabs(SD_A(imax, imax)) >= alpha * rowmax) kp = imax;
      else { kp = imax; kstep = 2; }
    }
    {
      int kk = k + kstep - 1;
      if (kp != kk) {  /* symmetric interchange of kk and kp: whole rows and columns */
        double tmp;
        for (j = 0; j < n; ++j) { tmp = SD_A(kk, j); SD_A(kk, j) = SD_A(kp, j); SD_A(kp, j) = tmp; }
        for (i = 0; i < n; ++i) { tmp = SD_A(i, kk); SD_A(i, kk) = SD_A(i, kp); SD_A(i, kp) = tmp; }
      }
      c->dpiv[k] = kp;
      if (kstep == 2) c->dpiv[k + 1] = -1;
    }
    if (kstep == 1) {
      double dkk = SD_A(k, k);
      if (dkk < 0) neg++;
      for (i = k + 1; i < n; ++i) c->dw[i] = SD_A(i, k);
      for (j = k + 1; j < n; ++j) {
        double f = c->dw[j] / dkk;
        for (i = k + 1; i < n; ++i) SD_A(i, j) -= c->dw[i] * f;
      }
      for (i = k + 1; i < n; ++i) SD_A(i, k) = c->dw[i] / dkk;
    } else {
      double d11 = SD_A(k, k), d21 = SD_A(k + 1, k), d22 = SD_A(k + 1, k + 1);
      double det = d11 * d22 - d21 * d21;
      if (det < 0) neg++;                 /* one of each sign */
      else if (d11 + d22 < 0) neg += 2;   /* both negative */
      for (j = k + 2; j < n; ++j) {
        double w0 = SD_A(j, k), w1 = SD_A(j, k + 1);
        double l0 = (d22 * w0 - d21 * w1) / det, l1 = (d11 * w1 - d21 * w0) / det;
        for (i = k + 2; i < n; ++i) SD_A(i, j) -= SD_A(i, k) * l0 + SD_A(i, k + 1) * l1;
        c->dw[j] = l0;
        SD_A(k, j) = l1;  /* park l1 in the (dead) upper part */
      }
      for (j = k + 2; j < n; ++j) { SD_A(j, k) = c->dw[j]; SD_A(j, k + 1) = SD_A(k, j); }
    }
    k += kstep;
  }
#undef SD_A
  return neg;
}

static void sd_ldl_dense_solve(const struct sd_ldl* c, double* x) {
  /* P A P' = L D L' (the interchanges were applied to whole rows, L's too): x <- P x first */
  int n = c->n, k, i;
  const double* a = c->da;
#define SD_A(r, q) a[(size_t) (q) * n + (r)]
  for (k = 0; k < n;) {
    int two = k + 1 < n && c->dpiv[k + 1] == -1, kk = k + two, kp = c->dpiv[k];
    if (kp != kk) { double t = x[kk]; x[kk] = x[kp]; x[kp] = t; }
    k += 1 + two;
  }
  for (k = 0; k < n;) {  /* L (unit; a 2x2 block's off-diagonal is D's) */
    int two = k + 1 < n && c->dpiv[k + 1] == -1;
    for (i = k + 1 + two; i < n; ++i) {
      x[i] -= SD_A(i, k) * x[k];
      if (two) x[i] -= SD_A(i, k + 1) * x[k + 1];
    }
    k += 1 + two;
  }
  for (k = 0; k < n;) {  /* D */
    if (k + 1 < n && c->dpiv[k + 1] == -1) {
      double d11 = SD_A(k, k), d21 = SD_A(k + 1, k), d22 = SD_A(k + 1, k + 1);
      double det = d11 * d22 - d21 * d21, b0 = x[k], b1 = x[k + 1];
      x[k] = (d22 * b0 - d21 * b1) / det;
      x[k + 1] = (d11 * b1 - d21 * b0) / det;
      k += 2;
    } else {
      x[k] /= SD_A(k, k);
      k += 1;
    }
  }
  for (k = n - 1; k >= 0;) {  /* L' */
    int two = k >= 1 && c->dpiv[k] == -1, k0 = two ? k - 1 : k;
    for (i = k + 1; i < n; ++i) {
      x[k0] -= SD_A(i, k0) * x[i];
      if (two) x[k] -= SD_A(i, k) * x[i];
    }
    k = k0 - 1;
  }
  for (k = n - 1; k >= 0;) {  /* P' */
    int two = k >= 1 && c->dpiv[k] == -1, k0 = two ? k - 1 : k, kp = c->dpiv[k0];
    if (kp != k) { double t = x[k]; x[k] = x[kp]; x[kp] = t; }
    k = k0 - 1;
  }
#undef SD_A
}

/* The factorisation of the values a (Ipopt's triplet order). Returns the number of negative
   pivots, -1 singular, -2 out of memory. */
static int sd_ldl_factor(struct sd_ldl* c, const double* a, double pivtol) {
  int n = c->n, k, p, neg = 0, t;
  double* ax = c->ax;
  memset(ax, 0, sizeof(double) * c->nnz_a);
  for (t = 0; t < c->nz; ++t) ax[c->map[t]] += a[t];
  c->dense = 0;
  if (pivtol <= 1.5e-8) {
    for (k = 0; k < n; ++k) c->rowmax[k] = 0.0;
    for (k = 0; k < n; ++k)
      for (p = c->ap[k]; p < c->ap[k + 1]; ++p) {
        double v = fabs(ax[p]);
        int i = c->ai[p];
        if (v > c->rowmax[k]) c->rowmax[k] = v;
        if (v > c->rowmax[i]) c->rowmax[i] = v;
      }
    for (k = 0; k < n; ++k) {  /* LDL's ldl_numeric: row k of L, then d_k */
      int top = n, len, i;
      double yk;
      c->y[k] = 0.0;
      c->flag[k] = k;
      c->lnz[k] = 0;
      for (p = c->ap[k]; p < c->ap[k + 1]; ++p) {
        i = c->ai[p];
        c->y[i] += ax[p];
        for (len = 0; c->flag[i] != k; i = c->parent[i]) {
          c->pattern[len++] = i;
          c->flag[i] = k;
        }
        while (len > 0) c->pattern[--top] = c->pattern[--len];
      }
      yk = c->y[k];
      c->y[k] = 0.0;
      for (; top < n; ++top) {
        int q, p2;
        double yi, lki;
        i = c->pattern[top];
        yi = c->y[i];
        c->y[i] = 0.0;
        p2 = c->lp[i] + c->lnz[i];
        for (q = c->lp[i]; q < p2; ++q) c->y[c->li[q]] -= c->lx[q] * yi;
        lki = yi / c->d[i];
        yk -= lki * yi;
        c->li[p2] = k;
        c->lx[p2] = lki;
        c->lnz[i]++;
      }
      c->d[k] = yk;
      if (!(fabs(yk) > 1e-13 * c->rowmax[k]) || !isfinite(yk)) break;
      if (yk < 0) neg++;
    }
    if (k == n) { seadrone_ldl_stats[0]++; return neg; }
    for (; k < n; ++k) c->y[k] = 0.0;  /* leave y clean */
    memset(c->y, 0, sizeof(double) * n);
  }
  /* dense Bunch-Kaufman */
  if (!c->da) {
    c->da = malloc(sizeof(double) * (size_t) n * n);
    c->dpiv = malloc(sizeof(int) * n);
    c->dw = malloc(sizeof(double) * n);
    if (!c->da || !c->dpiv || !c->dw) {
      free(c->da); free(c->dpiv); free(c->dw); c->da = 0; c->dpiv = 0; c->dw = 0;
      return -2;
    }
  }
  memset(c->da, 0, sizeof(double) * (size_t) n * n);
  for (k = 0; k < n; ++k)
    for (p = c->ap[k]; p < c->ap[k + 1]; ++p) {
      int i = c->ai[p];  /* permuted indices: the dense matrix is P A P' too */
      c->da[(size_t) k * n + i] = ax[p];
      c->da[(size_t) i * n + k] = ax[p];
    }
  c->dense = 1;
  neg = sd_ldl_dense_factor(c);
  if (neg < 0) { seadrone_ldl_stats[2]++; return -1; }
  seadrone_ldl_stats[1]++;
  return neg;
}

static void sd_ldl_solve(struct sd_ldl* c, double* rhs) {
  int n = c->n, k, p;
  double* x = c->y;  /* work: P rhs */
  for (k = 0; k < n; ++k) x[k] = rhs[c->perm[k]];
  if (c->dense) {
    sd_ldl_dense_solve(c, x);
  } else {
    for (k = 0; k < n; ++k) {
      double xk = x[k];
      for (p = c->lp[k]; p < c->lp[k + 1]; ++p) x[c->li[p]] -= c->lx[p] * xk;
    }
    for (k = 0; k < n; ++k) x[k] /= c->d[k];
    for (k = n - 1; k >= 0; --k) {
      double xk = x[k];
      for (p = c->lp[k]; p < c->lp[k + 1]; ++p) xk -= c->lx[p] * x[c->li[p]];
      x[k] = xk;
    }
  }
  for (k = 0; k < n; ++k) rhs[c->perm[k]] = x[k];
  memset(x, 0, sizeof(double) * n);
}


static void sd_kkt_free(struct sd_kkt* c) {
  free(c->key); free(c->t_slot); free(c->t_kind); free(c->t_pair); free(c->t_jd);
  free(c->jd_start); free(c->jd_col); free(c->jd_slot); free(c->cl_start); free(c->cl_slot);
  free(c->rv); free(c->jd); free(c->sig); free(c->bb); free(c->del); free(c->rr); free(c->two);
  sd_ldl_free(&c->r);
  memset(c, 0, sizeof *c);
}

/* Which pair row an index of Ipopt's matrix is: 0 x, 1 s, 2 c, 3 d; *k its index there. */
static int sd_kkt_kind(const struct sd_kkt* c, int i, int* k) {
  if (i < c->n_x) { *k = i; return 0; }
  i -= c->n_x;
  if (i < c->n_d) { *k = i; return 1; }
  i -= c->n_d;
  if (i < c->n_c) { *k = i; return 2; }
  *k = i - c->n_c;
  return 3;
}

static int sd_kkt_analyse(struct sd_kkt* c, int n, int nz, const int* irn, const int* jcn) {
  int t, k, q, nzr, nd;
  int *rirn = 0, *rjcn = 0, *cnt = 0, ok = 0;
  c->n = n; c->nz = nz;
  c->key = malloc(sizeof(int) * 2 * (size_t) (nz ? nz : 1));
  c->t_slot = malloc(sizeof(int) * (size_t) (nz ? nz : 1));
  c->t_kind = calloc(nz ? nz : 1, sizeof(int));
  c->t_pair = calloc(nz ? nz : 1, sizeof(int));
  c->t_jd = calloc(nz ? nz : 1, sizeof(int));
  if (!c->key || !c->t_slot || !c->t_kind || !c->t_pair || !c->t_jd) return 0;
  memcpy(c->key, irn, sizeof(int) * nz);
  memcpy(c->key + nz, jcn, sizeof(int) * nz);
  for (t = 0; t < nz; ++t)
    if (irn[t] < 1 || irn[t] > n || jcn[t] < 1 || jcn[t] > n) return 0;
  c->n_x = sd_ldl_hint_x; c->n_c = sd_ldl_hint_c; c->n_d = sd_ldl_hint_d;
  if (c->n_x < 0 || c->n_c < 0 || c->n_d < 0 || c->n_x + c->n_c + 2 * c->n_d != n) {
    c->n_x = n; c->n_c = 0; c->n_d = 0;  /* unknown: R is Ipopt's matrix, no order split */
  }
  nd = c->n_d;
  /* the pairs' structure: s_k only with itself and d_k, d_k only with itself, s_k and x */
  for (t = 0; t < nz && nd > 0; ++t) {
    int ki, kj, a = sd_kkt_kind(c, irn[t] - 1, &ki), b = sd_kkt_kind(c, jcn[t] - 1, &kj);
    if (a > b || (a == b && ki > kj)) { int tmp = a; a = b; b = tmp; tmp = ki; ki = kj; kj = tmp; }
    if ((a == 1 || b == 1) && !((a == 1 && b == 1 && ki == kj) || (a == 1 && b == 3 && ki == kj)))
      nd = 0;
    else if (b == 3 && !(a == 0 || a == 1 || (a == 3 && ki == kj)))
      nd = 0;
  }
  if (nd == 0 && c->n_d > 0) { c->n_x += c->n_d; c->n_c += c->n_d; c->n_d = 0; }
  /* R: x, c, d rows when pairs, else Ipopt's own rows (x then the rest) */
  c->nr = c->n_d ? c->n_x + c->n_c + c->n_d : n;
  c->jd_start = calloc(c->n_d + 1, sizeof(int));
  c->cl_start = calloc(c->n_d + 1, sizeof(int));
  cnt = calloc(c->n_d + 1, sizeof(int));
  if (!c->jd_start || !c->cl_start || !cnt) goto out;
  /* Jd columns per pair: count triplets (an upper bound on unique columns) */
  for (t = 0; t < nz; ++t) {
    int ki, kj, a, b;
    c->t_slot[t] = -1;
    if (!c->n_d) continue;
    a = sd_kkt_kind(c, irn[t] - 1, &ki); b = sd_kkt_kind(c, jcn[t] - 1, &kj);
    if (a == 3 && b == 0) c->jd_start[ki + 1]++;
    else if (b == 3 && a == 0) c->jd_start[kj + 1]++;
  }
  for (k = 0; k < c->n_d; ++k) c->jd_start[k + 1] += c->jd_start[k];
  c->jd_col = malloc(sizeof(int) * (size_t) (c->jd_start[c->n_d] + 1));
  c->jd_slot = malloc(sizeof(int) * (size_t) (c->jd_start[c->n_d] + 1));
  if (!c->jd_col || !c->jd_slot) goto out;
  for (t = 0; t < nz; ++t) {  /* unique columns, in first-seen order */
    int ki, kj, a, b, pair = -1, col = -1;
    if (!c->n_d) break;
    a = sd_kkt_kind(c, irn[t] - 1, &ki); b = sd_kkt_kind(c, jcn[t] - 1, &kj);
    if (a == 3 && b == 0) { pair = ki; col = kj; }
    else if (b == 3 && a == 0) { pair = kj; col = ki; }
    if (pair < 0) continue;
    for (q = c->jd_start[pair]; q < c->jd_start[pair] + cnt[pair]; ++q)
      if (c->jd_col[q] == col) break;
    if (q == c->jd_start[pair] + cnt[pair]) { c->jd_col[q] = col; cnt[pair]++; }
    c->t_kind[t] = 3; c->t_pair[t] = pair; c->t_jd[t] = q;
  }
  /* compact the per-pair column lists */
  {
    int w = 0;
    for (k = 0; k < c->n_d; ++k) {
      int from = c->jd_start[k], m = cnt[k];
      for (q = 0; q < m; ++q) c->jd_col[w + q] = c->jd_col[from + q];
      for (t = 0; t < nz; ++t)
        if (c->t_kind[t] == 3 && c->t_pair[t] == k) c->t_jd[t] += w - from;
      c->jd_start[k] = w;
      w += m;
    }
    c->jd_start[c->n_d] = w;
  }
  for (k = 0; k < c->n_d; ++k) {
    int m = c->jd_start[k + 1] - c->jd_start[k];
    c->cl_start[k + 1] = c->cl_start[k] + m * (m + 1) / 2;
  }
  /* R's slots: Ipopt's entries outside the pairs, then Jd, d diagonals, cliques */
  nzr = 0;
  for (t = 0; t < nz; ++t) {
    int ki, kj, a, b;
    if (c->n_d) {
      a = sd_kkt_kind(c, irn[t] - 1, &ki); b = sd_kkt_kind(c, jcn[t] - 1, &kj);
      if (a == 1 || b == 1) {  /* sigma (s_k, s_k) or b (s_k, d_k) */
        c->t_kind[t] = (a == 1 && b == 1) ? 0 : 1;
        c->t_pair[t] = a == 1 ? ki : kj;
        continue;
      }
      if (a == 3 && b == 3) { c->t_kind[t] = 2; c->t_pair[t] = ki; continue; }
      if (c->t_kind[t] == 3) continue;
    }
    c->t_slot[t] = nzr++;
  }
  {
    int n_jd = c->jd_start[c->n_d], n_cl = c->cl_start[c->n_d];
    int total = nzr + n_jd + c->n_d + n_cl;
    rirn = malloc(sizeof(int) * (size_t) (total + 1));
    rjcn = malloc(sizeof(int) * (size_t) (total + 1));
    c->cl_slot = malloc(sizeof(int) * (size_t) (n_cl + 1));
    if (!rirn || !rjcn || !c->cl_slot) goto out;
    for (t = 0; t < nz; ++t) {
      int ki, kj, a, b, ri, rj;
      if (c->t_slot[t] < 0) continue;
      if (!c->n_d) { ri = irn[t]; rj = jcn[t]; }
      else {
        a = sd_kkt_kind(c, irn[t] - 1, &ki); b = sd_kkt_kind(c, jcn[t] - 1, &kj);
        ri = 1 + (a == 0 ? ki : a == 2 ? c->n_x + ki : c->n_x + c->n_c + ki);
        rj = 1 + (b == 0 ? kj : b == 2 ? c->n_x + kj : c->n_x + c->n_c + kj);
      }
      rirn[c->t_slot[t]] = ri; rjcn[c->t_slot[t]] = rj;
    }
    for (k = 0; k < c->n_d; ++k)
      for (q = c->jd_start[k]; q < c->jd_start[k + 1]; ++q) {
        c->jd_slot[q] = nzr;
        rirn[nzr] = 1 + c->n_x + c->n_c + k; rjcn[nzr] = 1 + c->jd_col[q]; nzr++;
      }
    c->d_diag_slot0 = nzr;
    for (k = 0; k < c->n_d; ++k) {
      rirn[nzr] = rjcn[nzr] = 1 + c->n_x + c->n_c + k; nzr++;
    }
    for (k = 0; k < c->n_d; ++k) {
      int a, b, w = c->cl_start[k];
      for (a = c->jd_start[k]; a < c->jd_start[k + 1]; ++a)
        for (b = a; b < c->jd_start[k + 1]; ++b) {
          c->cl_slot[w++] = nzr;
          rirn[nzr] = 1 + c->jd_col[b]; rjcn[nzr] = 1 + c->jd_col[a]; nzr++;
        }
    }
    c->nzr = nzr;
  }
  c->rv = malloc(sizeof(double) * (size_t) (c->nzr + 1));
  c->jd = malloc(sizeof(double) * (size_t) (c->jd_start[c->n_d] + 1));
  c->sig = malloc(sizeof(double) * (size_t) (c->n_d + 1));
  c->bb = malloc(sizeof(double) * (size_t) (c->n_d + 1));
  c->del = malloc(sizeof(double) * (size_t) (c->n_d + 1));
  c->two = calloc(c->n_d + 1, 1);
  c->rr = malloc(sizeof(double) * (size_t) (c->nr + 1));
  if (!c->rv || !c->jd || !c->sig || !c->bb || !c->del || !c->two || !c->rr) goto out;
  ok = sd_ldl_analyse(&c->r, c->nr, c->nzr, rirn, rjcn,
                      c->n_d ? c->n_x : (sd_ldl_hint_x >= 0 && sd_ldl_hint_d >= 0 &&
                                         sd_ldl_hint_x + sd_ldl_hint_c + 2 * sd_ldl_hint_d == n
                                             ? sd_ldl_hint_x + sd_ldl_hint_d : n));
out:
  free(rirn); free(rjcn); free(cnt);
  return ok;
}

/* Returns the number of negative eigenvalues, -1 singular, -2 out of memory. */
static int sd_kkt_factor(struct sd_kkt* c, const double* a, double pivtol) {
  int t, k, q, neg = 0, inner;
  memset(c->rv, 0, sizeof(double) * c->nzr);
  for (k = 0; k < c->n_d; ++k) c->sig[k] = c->bb[k] = c->del[k] = 0.0;
  if (c->n_d) memset(c->jd, 0, sizeof(double) * c->jd_start[c->n_d]);
  for (t = 0; t < c->nz; ++t) {
    if (c->t_slot[t] >= 0) { c->rv[c->t_slot[t]] += a[t]; continue; }
    switch (c->t_kind[t]) {
      case 0: c->sig[c->t_pair[t]] += a[t]; break;
      case 1: c->bb[c->t_pair[t]] += a[t]; break;
      case 2: c->del[c->t_pair[t]] += a[t]; break;
      default: c->jd[c->t_jd[t]] += a[t]; break;
    }
  }
  for (k = 0; k < c->n_d; ++k) {
    double sg = c->sig[k], b = c->bb[k], dd = c->del[k];
    if (sg == 0.0 && b == 0.0) { seadrone_ldl_stats[2]++; return -1; }
    if (fabs(sg) >= fabs(b)) {  /* s_k by itself */
      c->two[k] = 0;
      neg += sg < 0.0;
      c->rv[c->d_diag_slot0 + k] = dd - b * b / sg;
      for (q = c->jd_start[k]; q < c->jd_start[k + 1]; ++q) c->rv[c->jd_slot[q]] = c->jd[q];
    } else {  /* the 2x2 pivot (s_k, d_k) */
      double det = sg * dd - b * b, f = -sg / det;
      int a0, a1, w = c->cl_start[k];
      c->two[k] = 1;
      neg += det < 0.0 ? 1 : (sg + dd < 0.0 ? 2 : 0);
      c->rv[c->d_diag_slot0 + k] = 1.0;
      for (a0 = c->jd_start[k]; a0 < c->jd_start[k + 1]; ++a0)
        for (a1 = a0; a1 < c->jd_start[k + 1]; ++a1) c->rv[c->cl_slot[w++]] = f * c->jd[a0] * c->jd[a1];
    }
  }
  inner = sd_ldl_factor(&c->r, c->rv, pivtol);
  return inner < 0 ? inner : inner + neg;
}

static void sd_kkt_solve(struct sd_kkt* c, double* rhs) {
  int k, q, nx = c->n_x, nc = c->n_c, nd = c->n_d;
  double* rr = c->rr;
  if (!nd) { sd_ldl_solve(&c->r, rhs); return; }
  for (k = 0; k < nx; ++k) rr[k] = rhs[k];
  for (k = 0; k < nc; ++k) rr[nx + k] = rhs[nx + nd + k];
  for (k = 0; k < nd; ++k) {
    double rs = rhs[nx + k], rd = rhs[nx + nd + nc + k], sg = c->sig[k], b = c->bb[k];
    if (!c->two[k]) {
      rr[nx + nc + k] = rd - b / sg * rs;
    } else {
      double det = sg * c->del[k] - b * b, td = (-b * rs + sg * rd) / det;
      for (q = c->jd_start[k]; q < c->jd_start[k + 1]; ++q) rr[c->jd_col[q]] -= c->jd[q] * td;
      rr[nx + nc + k] = 0.0;
    }
  }
  sd_ldl_solve(&c->r, rr);
  for (k = 0; k < nd; ++k) {
    double rs = rhs[nx + k], rd = rhs[nx + nd + nc + k], sg = c->sig[k], b = c->bb[k];
    double y, sv;
    if (!c->two[k]) {
      y = rr[nx + nc + k];
      sv = (rs - b * y) / sg;
    } else {
      double dd = c->del[k], det = sg * dd - b * b, jx = 0.0, qd;
      for (q = c->jd_start[k]; q < c->jd_start[k + 1]; ++q) jx += c->jd[q] * rr[c->jd_col[q]];
      qd = rd - jx;
      sv = (dd * rs - b * qd) / det;
      y = (-b * rs + sg * qd) / det;
    }
    rhs[nx + k] = sv;
    rhs[nx + nd + nc + k] = y;
  }
  for (k = 0; k < nx; ++k) rhs[k] = rr[k];
  for (k = 0; k < nc; ++k) rhs[nx + nd + k] = rr[nx + k];
}

static struct sd_kkt* sd_kkt_find(const int* tag) {
  int i = tag[0];
  if (tag[2] != SD_LDL_MAGIC || i < 0 || i >= SD_LDL_CONTEXTS) return 0;
  if (!sd_kkt_ctx[i].in_use || sd_kkt_ctx[i].gen != tag[1]) return 0;
  return &sd_kkt_ctx[i];
}

/* The context for this structure and split: a kept one, else a new analysis (the least
   recently used context replaced). */
static struct sd_kkt* sd_kkt_context(int n, int nz, const int* irn, const int* jcn) {
  int i;
  struct sd_kkt* oldest = &sd_kkt_ctx[0];
  sd_ldl_clock++;
  for (i = 0; i < SD_LDL_CONTEXTS; ++i) {
    struct sd_kkt* c = &sd_kkt_ctx[i];
    if (c->in_use && c->n == n && c->nz == nz && c->hint_x == sd_ldl_hint_x &&
        c->hint_c == sd_ldl_hint_c && c->hint_d == sd_ldl_hint_d &&
        memcmp(c->key, irn, sizeof(int) * nz) == 0 &&
        memcmp(c->key + nz, jcn, sizeof(int) * nz) == 0) {
      c->last_used = sd_ldl_clock;
      seadrone_ldl_stats[4]++;
      return c;
    }
    if (!c->in_use || (oldest->in_use && c->last_used < oldest->last_used)) oldest = c;
  }
  sd_kkt_free(oldest);
  oldest->in_use = 1;
  oldest->gen = ++sd_ldl_gen;
  oldest->last_used = sd_ldl_clock;
  oldest->hint_x = sd_ldl_hint_x; oldest->hint_c = sd_ldl_hint_c; oldest->hint_d = sd_ldl_hint_d;
  if (!sd_kkt_analyse(oldest, n, nz, irn, jcn)) { sd_kkt_free(oldest); return 0; }
  seadrone_ldl_stats[3]++;
  return oldest;
}

/* ---- MA27's interface (Fortran calling convention: everything by pointer) ---- */
static void seadrone_ma27id(int* icntl, double* cntl) {
  memset(icntl, 0, sizeof(int) * 30);
  memset(cntl, 0, sizeof(double) * 5);
  cntl[0] = 0.1;
}

static void seadrone_ma27ad(int* n, int* nz, const int* irn, const int* icn, int* iw, int* liw,
                            int* ikeep, int* iw1, int* nsteps, int* iflag, int* icntl,
                            double* cntl, int* info, double* ops) {
  struct sd_kkt* c = sd_kkt_context(*n, *nz, irn, icn);
  (void) iw; (void) liw; (void) iw1; (void) icntl; (void) cntl;
  memset(info, 0, sizeof(int) * 20);
  *ops = 0.0;
  *nsteps = 1;
  if (!c) { *iflag = info[0] = -5; return; }  /* out of memory or a bad index */
  ikeep[0] = (int) (c - sd_kkt_ctx);
  ikeep[1] = c->gen;
  ikeep[2] = SD_LDL_MAGIC;
  *iflag = 0;
  info[4] = *nz > 3 ? *nz : 3;  /* NRLNEC: Ipopt's A holds the values only */
  info[5] = 3;                  /* NIRNEC: the context's tag */
}

static void seadrone_ma27bd(int* n, int* nz, const int* irn, const int* icn, double* a,
                            int* la, int* iw, int* liw, int* ikeep, int* nsteps, int* maxfrt,
                            int* iw1, int* icntl, double* cntl, int* info) {
  struct sd_kkt* c = sd_kkt_find(ikeep);
  int neg;
  (void) la; (void) iw1; (void) icntl; (void) liw;
  memset(info, 0, sizeof(int) * 20);
  if (!c || c->n != *n || c->nz != *nz) c = sd_kkt_context(*n, *nz, irn, icn);
  if (!c) { info[0] = -5; return; }
  *nsteps = 1;
  *maxfrt = 1;
  neg = sd_kkt_factor(c, a, cntl[0]);
  iw[0] = (int) (c - sd_kkt_ctx);
  iw[1] = c->gen;
  iw[2] = SD_LDL_MAGIC;
  if (neg < 0) { info[0] = -5; info[1] = 0; return; }
  info[0] = 0;
  info[14] = neg;
}

static void seadrone_ma27cd(int* n, double* a, int* la, int* iw, int* liw, double* w,
                            int* maxfrt, double* rhs, int* iw1, int* nsteps, int* icntl,
                            int* info) {
  struct sd_kkt* c = sd_kkt_find(iw);
  (void) a; (void) la; (void) liw; (void) w; (void) maxfrt; (void) iw1; (void) nsteps;
  (void) icntl; (void) info;
  if (c && c->n == *n) sd_kkt_solve(c, rhs);
}
