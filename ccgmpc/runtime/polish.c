/*
 * Compiled active-set polish and KKT check of ccgmpc.runtime.polish.
 *
 * The mathematics, the names and the active-set rules are those of the Python
 * module docstring (ccgmpc/runtime/polish.py); this file is the same algorithm
 * without the interpreter: dense row-major data, one factorisation per Newton step (block
 * Cholesky with a Schur complement where the w block is clearly positive definite, else LU
 * with partial pivoting; BLOCK_PIVOT), no allocation (the caller passes the workspace), no global state, so one
 * problem description may be used from several threads with one workspace each.
 *
 * Problem in Clarabel form:  min 1/2 z'Pz + q'z  s.t.  A z + s = b,  s in K,
 * K = {0}^{n_eq} x R+^{n_nn} x SOC x ... (rows in any order, given by index lists).
 *
 * C API: ccg_polish_abi, ccg_polish_dwork, ccg_polish_iwork, ccg_kkt, ccg_polish as
 * before; added ccg_polish_layout (the struct's layout report, checked against the ctypes
 * mirror at load).  ABI 2 (was 1): ccg_polish_problem gained one last field, double
 * reg_multiplier, after tol_stat (the regularisation of the multiplier block of the
 * Newton matrix, 1e-14 in polish.py; reg now applies to the w block only); the other
 * fields, their order and types are unchanged.  Plain C99 (HOT is empty where
 * target_clones is missing).
 */
#ifdef CCG_PYTHON_MODULE
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#endif
#include <math.h>
#include <stddef.h>
#include <string.h>

#include "ccg_common.h"

#define CCG_POLISH_ABI 2

/* The problem's fields, in the order of the struct (and of its ctypes mirror in polish.py). */
#define CCG_POLISH_FIELDS(X)                                                                 \
    X(int, n) X(int, m) X(int, n_eq) X(int, n_nn) X(int, n_soc) X(int, n_w)                  \
    X(const int *, P_ptr) X(const int *, P_idx) /* P (symmetric, both triangles) in CSR */   \
    X(const double *, P_val)                                                                 \
    X(const double *, q)                        /* n */                                      \
    X(const int *, A_ptr) X(const int *, A_idx) /* A (m x n) in CSR */                       \
    X(const double *, A_val)                                                                 \
    X(const double *, N)                        /* n x n_w, orthonormal basis of null(A_E) */\
    X(const double *, AEp)                      /* n x n_eq, A_E^+ */                        \
    X(const double *, AEtp)                     /* n_eq x n, (A_E')^+ */                     \
    X(const double *, AN)                       /* m x n_w, A N */                           \
    X(const double *, NPN)                      /* n_w x n_w, N'PN */                        \
    X(const int *, eq)                          /* n_eq zero-cone rows */                    \
    X(const int *, nn)                          /* n_nn non-negative rows */                 \
    X(const int *, head)                        /* n_soc first row of every SOC block */     \
    X(const int *, dim)                         /* n_soc its size (>= 1) */                  \
    X(double, active_tol) /* see ACTIVE_TOL */ X(double, step_tol) X(double, residual_tol)   \
    X(double, reg) X(int, newton_steps) X(int, rounds)                                       \
    X(double, tol_primal) X(double, tol_dual) X(double, tol_comp) X(double, tol_stat)         \
    X(double, reg_multiplier) /* regularisation of the multiplier block (reg: the w block) */

typedef struct {
    CCG_POLISH_FIELDS(CCG_DECLARE)
} ccg_polish_problem;

enum { CONE_OFF = 0, CONE_APEX = 1, CONE_BOUND = 2 };

/* Newton gives up when its residual grows past this multiple of the first one: from an
 * interior-point start that happens only for a wrong active set, and the KKT check would
 * refuse the result anyway (a failed polish then costs one factorisation, not twelve). */
#define DIVERGED 1e6
/* Factorisations one polish may spend over all its active-set rounds: a converging polish
 * needs one to three; past this it is not converging and gives up. */
#define MAX_FACTORS 8
/* A Newton step reuses the last factorisation (a chord step) while the residual falls by
 * this factor per step, else the matrix is factored again.  At 0.25 the chord steps of the
 * edge states of S_12 often ran out of steps (NEWTON_STEPS) at a residual the KKT check
 * refused, and the tick continued the interior-point iteration to polish again; at 0.1 the
 * first polish certifies more of them (docs/performance.md, "The polish's factorisation"). */
#define CHORD_RATE 0.1
/* The block factorisation of the Newton matrix (block_factor) is used only while every
 * pivot of its two Cholesky factors exceeds this fraction of its diagonal entry.  The w
 * block is singular up to reg on states whose active set leaves generator variables free;
 * there the Schur complement C Hs^{-1} C' carries errors of order 1/reg, the pivots show it
 * (down to 1e-9 of their diagonal entries), and the LU factorisation of the whole matrix
 * runs instead, for the rest of that polish (the later matrices, nearer the solution, are
 * refused too as a rule). */
#define BLOCK_PIVOT 1e-6

int ccg_polish_abi(void) { return CCG_POLISH_ABI; }

/* sizeof(ccg_polish_problem), then the offset and size of each field (ccg_layout). */
size_t ccg_polish_layout(size_t *out, size_t cap) {
#define CCG_STRUCT ccg_polish_problem
    const size_t report[] = {sizeof(CCG_STRUCT), CCG_POLISH_FIELDS(CCG_OFFSET_SIZE)};
#undef CCG_STRUCT
    return ccg_layout(report, sizeof report / sizeof *report, out, cap);
}

/* n rounded up to a multiple of 8 (the stride of the packed rows, whole 4 x 8 tiles). */
static int pad8(int n) { return (n + 7) & ~7; }

/* The largest Newton matrix: n_w + nl + nk with nl the linear rows (active non-negative
 * rows, every row of a cone at its apex) and nk the cones on their boundary; a cone is at
 * most one of the two and has at least one row, so nl + nk <= n_nn + sum of dim = m - n_eq. */
static int size_cap(const ccg_polish_problem *p) { return p->n_w + p->m - p->n_eq; }

typedef struct {
    double *K, *F, *step, *zp, *z, *grad, *tmp, *s, *sk, *ylin, *ybase, *alpha, *w, *c, *g0, *weight;
    double *Ap;   /* the bound rows of AN, packed and zero-padded to pad8(n_w) */
    double *keep; /* the lower triangle of the w block while block_factor tries it */
    int *piv, *lin, *brows, *bseg, *active, *cone, *bcone;
    int nl, nb, nk, factors;
    int blocked; /* the last factorisation is block_factor's (else lu_factor's) */
    int lu_only; /* block_factor refused once in this polish: lu_factor from then on */
} work_t;

/* Points w's arrays into d and iw and returns the doubles (ints: *ints) they take; with
 * d = iw = NULL (and w = NULL) it only measures, so the layout is the one source of the
 * workspace's size. */
static size_t carve(const ccg_polish_problem *p, double *d, int *iw, work_t *w, size_t *ints) {
    work_t unused;
    if (w == NULL) w = &unused;
    size_t S = (size_t)size_cap(p), n = (size_t)p->n, m = (size_t)p->m, k = (size_t)p->n_soc;
    struct { double **at; size_t n; } dparts[] = {
        {&w->K, S * S}, {&w->F, S}, {&w->step, S}, {&w->ylin, S}, {&w->alpha, S}, {&w->w, S},
        {&w->g0, S}, {&w->zp, n}, {&w->z, n}, {&w->grad, n}, {&w->tmp, n}, {&w->s, m},
        {&w->sk, m}, {&w->ybase, m}, {&w->c, m}, {&w->weight, m},
        {&w->Ap, m * (size_t)pad8(p->n_w)}, {&w->keep, (size_t)p->n_w * (size_t)p->n_w},
    };
    struct { int **at; size_t n; } iparts[] = {
        {&w->piv, S}, {&w->lin, m}, {&w->brows, m}, {&w->bseg, m}, {&w->active, m},
        {&w->cone, k}, {&w->bcone, k},
    };
    size_t used = 0, iused = 0;
    for (size_t i = 0; i < sizeof dparts / sizeof *dparts; ++i) {
        *dparts[i].at = d ? d + used : NULL;
        used += dparts[i].n;
    }
    for (size_t i = 0; i < sizeof iparts / sizeof *iparts; ++i) {
        *iparts[i].at = iw ? iw + iused : NULL;
        iused += iparts[i].n;
    }
    if (ints) *ints = iused;
    return used;
}

/* Doubles and ints the caller must provide for one workspace. */
size_t ccg_polish_dwork(const ccg_polish_problem *p) { return carve(p, NULL, NULL, NULL, NULL); }

size_t ccg_polish_iwork(const ccg_polish_problem *p) {
    size_t ints = 0;
    carve(p, NULL, NULL, NULL, &ints);
    return ints;
}

/* a'b with four partial sums: lane k of one vector sums the terms i = k mod 4 in order (the
 * tail goes to lane 0), then (s0 + s1) + (s2 + s3) -- the sums of four scalar accumulators
 * (as before issue 21), in one vector instruction per four terms. */
INLINE double dot(const double *a, const double *b, int n) {
    v4d acc = splat(0.0);
    int i = 0;
    for (; i + 4 <= n; i += 4) acc = madd(acc, load4(a + i), load4(b + i));
    double s[4];
    store4(s, acc);
    for (; i < n; ++i) s[0] += a[i] * b[i];
    return (s[0] + s[1]) + (s[2] + s[3]);
}

/* out = M v + add for M in CSR with `rows` rows (add may be NULL). */
static void csr_mv(const int *ptr, const int *idx, const double *val, int rows, const double *v,
                   const double *add, double sign, double *out) {
    for (int r = 0; r < rows; ++r) {
        double acc = 0.0;
        for (int t = ptr[r]; t < ptr[r + 1]; ++t) acc += val[t] * v[idx[t]];
        out[r] = (add ? add[r] : 0.0) + sign * acc;
    }
}

/* out = b - A z (all rows). */
static void slack(const ccg_polish_problem *p, const double *b, const double *z, double *out) {
    csr_mv(p->A_ptr, p->A_idx, p->A_val, p->m, z, b, -1.0, out);
}

/* v0 - ||v1:|| of block k (soc_gap). */
static double gap(const ccg_polish_problem *p, const double *v, int k) {
    return soc_gap(v + p->head[k], p->dim[k]);
}

static void lift(const ccg_polish_problem *p, const double *zp, const double *w, double *z) {
    for (int i = 0; i < p->n; ++i) z[i] = zp[i] + dot(p->N + (size_t)i * p->n_w, w, p->n_w);
}

/* g = N' v */
static void project(const ccg_polish_problem *p, const double *v, double *g) {
    for (int j = 0; j < p->n_w; ++j) g[j] = 0.0;
    for (int i = 0; i < p->n; ++i) {
        const double *row = p->N + (size_t)i * p->n_w;
        double vi = v[i];
        if (vi != 0.0)
            for (int j = 0; j < p->n_w; ++j) g[j] += row[j] * vi;
    }
}

/* out = P z + q + A' y */
static void stationarity(const ccg_polish_problem *p, const double *z, const double *y,
                         double *out) {
    csr_mv(p->P_ptr, p->P_idx, p->P_val, p->n, z, p->q, 1.0, out);
    for (int r = 0; r < p->m; ++r) {
        double yr = y[r];
        if (yr == 0.0) continue;
        for (int t = p->A_ptr[r]; t < p->A_ptr[r + 1]; ++t) out[p->A_idx[t]] += p->A_val[t] * yr;
    }
}

/* LU with partial pivoting of the S x S matrix K, in place.  -1 when singular. */
HOT static int lu_factor(double *K, int S, int *piv) {
    for (int c = 0; c < S; ++c) {
        int best = c;
        double big = fabs(K[(size_t)c * S + c]);
        for (int r = c + 1; r < S; ++r) {
            double v = fabs(K[(size_t)r * S + c]);
            if (v > big) { big = v; best = r; }
        }
        if (!(big > 0.0) || !isfinite(big)) return -1;
        piv[c] = best;
        if (best != c) {
            double *a = K + (size_t)c * S, *bb = K + (size_t)best * S;
            for (int j = 0; j < S; ++j) { double t = a[j]; a[j] = bb[j]; bb[j] = t; }
        }
        const double *pr = K + (size_t)c * S;
        double inv = 1.0 / pr[c];
        /* the rows below, two at a time: each pivot-row vector loaded once for both */
        int r = c + 1;
        for (; r + 2 <= S; r += 2) {
            double *r0 = K + (size_t)r * S, *r1 = r0 + S;
            double f0 = r0[c] * inv, f1 = r1[c] * inv;
            r0[c] = f0;
            r1[c] = f1;
            v4d m0 = splat(-f0), m1 = splat(-f1);
            int j = c + 1;
            for (; j + 4 <= S; j += 4) {
                v4d x = load4(pr + j);
                store4(r0 + j, madd(load4(r0 + j), m0, x));
                store4(r1 + j, madd(load4(r1 + j), m1, x));
            }
            for (; j < S; ++j) {
                r0[j] -= f0 * pr[j];
                r1[j] -= f1 * pr[j];
            }
        }
        for (; r < S; ++r) {
            double *row = K + (size_t)r * S;
            double f = row[c] * inv;
            row[c] = f;
            for (int j = c + 1; j < S; ++j) row[j] -= f * pr[j];
        }
    }
    return 0;
}

/* rhs <- K^-1 rhs with the factors of lu_factor (row swaps first, as LAPACK's getrs). */
HOT static void lu_apply(const double *K, int S, const int *piv, double *rhs) {
    for (int c = 0; c < S; ++c)
        if (piv[c] != c) { double t = rhs[c]; rhs[c] = rhs[piv[c]]; rhs[piv[c]] = t; }
    for (int r = 1; r < S; ++r) rhs[r] -= dot(K + (size_t)r * S, rhs, r);
    for (int r = S - 1; r >= 0; --r) {
        const double *row = K + (size_t)r * S;
        rhs[r] = (rhs[r] - dot(row + r + 1, rhs + r + 1, S - r - 1)) / row[r];
    }
}

/* Apply the step to (w, ylin, alpha); returns max |step| (NaN when not finite). */
static double update(const ccg_polish_problem *p, work_t *W, double *w, double *ylin,
                     double *alpha, int nl, int nk) {
    const int nw = p->n_w;
    for (int i = 0; i < nw; ++i) w[i] += W->step[i];
    for (int j = 0; j < nl; ++j) ylin[j] += W->step[nw + j];
    for (int k = 0; k < nk; ++k) alpha[k] += W->step[nw + nl + k];
    return max_abs(W->step, nw + nl + nk);
}

/* t[q] = r_q · x over [0, m) for four rows r_q sharing the loads of x: four-lane FMA sums
 * over [0, m & ~3), the rest added to lane 0, the lanes reduced as (l0 + l1) + (l2 + l3)
 * (the kernel of cholesky() and block_factor()). */
INLINE void dots4(const double *x, const double *r0, const double *r1, const double *r2,
                  const double *r3, int m, double t[4]) {
    int m4 = m & ~3;
    v4d s[4];
    madd4_rows(x, r0, r1, r2, r3, m4, s);
    double l[4][4];
    for (int q = 0; q < 4; ++q) store4(l[q], s[q]);
    for (int k = m4; k < m; ++k) {
        l[0][0] += r0[k] * x[k];
        l[1][0] += r1[k] * x[k];
        l[2][0] += r2[k] * x[k];
        l[3][0] += r3[k] * x[k];
    }
    for (int q = 0; q < 4; ++q) t[q] = (l[q][0] + l[q][1]) + (l[q][2] + l[q][3]);
}

/* In-place lower Cholesky factor of the n x n block at M (row stride ld); -1 unless every
 * pivot exceeds BLOCK_PIVOT times its diagonal entry.  Column j of L is computed four rows
 * at a time (each row's dot product with row j in one vector of four partial sums, as dot()
 * sums it). */
INLINE int cholesky(double *M, int n, int ld) {
    for (int j = 0; j < n; ++j) {
        double *rj = M + (size_t)j * ld;
        double djj = rj[j] - dot(rj, rj, j);
        if (!(djj > BLOCK_PIVOT * rj[j])) return -1;
        double ljj = sqrt(djj);
        rj[j] = ljj;
        int i = j + 1;
        for (; i + 4 <= n; i += 4) {
            double *r0 = M + (size_t)i * ld, *r1 = r0 + ld, *r2 = r1 + ld, *r3 = r2 + ld;
            double t[4];
            dots4(rj, r0, r1, r2, r3, j, t);
            r0[j] = (r0[j] - t[0]) / ljj;
            r1[j] = (r1[j] - t[1]) / ljj;
            r2[j] = (r2[j] - t[2]) / ljj;
            r3[j] = (r3[j] - t[3]) / ljj;
        }
        for (; i < n; ++i) {
            double *ri = M + (size_t)i * ld;
            ri[j] = (ri[j] - dot(ri, rj, j)) / ljj;
        }
    }
    return 0;
}

/* x = L^{-1} x for the lower factor L at M (row stride ld). */
INLINE void forward(const double *M, int n, int ld, double *x) {
    for (int i = 0; i < n; ++i) x[i] = (x[i] - dot(M + (size_t)i * ld, x, i)) / M[(size_t)i * ld + i];
}

/* x = L^{-T} x for the lower factor L at M (row stride ld), by the rows of L. */
INLINE void backward(const double *M, int n, int ld, double *x) {
    for (int i = n - 1; i >= 0; --i) {
        const double *li = M + (size_t)i * ld;
        double xi = x[i] / li[i];
        x[i] = xi;
        for (int j = 0; j < i; ++j) x[j] -= li[j] * xi;
    }
}

/* Block factorisation of K = [[Hs, B'], [-B, e I]] (assemble: Hs the w block, B the
 * nc = S - nw multiplier rows) in place, when Hs is positive definite: Hs = L L', the rows
 * of -B replaced by those of V' = (L^{-1} B')', the multiplier block by the Cholesky factor
 * of the Schur complement B Hs^{-1} B' + e I = V'V + e I.  Returns -1 when a pivot of Hs is
 * too small (BLOCK_PIVOT; K then as assembled: Hs's lower triangle is restored from its copy
 * in keep), -2 when one of the Schur complement is (K then spoilt). */
HOT static int block_factor(double *K, int S, int nw, double *keep) {
    for (int i = 0; i < nw; ++i) memcpy(keep + (size_t)i * nw, K + (size_t)i * S, sizeof(double) * (i + 1));
    if (cholesky(K, nw, S) != 0) {
        for (int i = 0; i < nw; ++i) memcpy(K + (size_t)i * S, keep + (size_t)i * nw, sizeof(double) * (i + 1));
        return -1;
    }
    int nc = S - nw;
    for (int j = 0; j < nc; ++j) {
        double *v = K + (size_t)(nw + j) * S;
        for (int i = 0; i < nw; ++i) v[i] = -v[i];
    }
    /* V' = B L^{-T}: the forward solve of L on four rows of B at a time, sharing the loads
     * of L's rows (each entry as forward() computes it) */
    int j = 0;
    for (; j + 4 <= nc; j += 4) {
        double *v0 = K + (size_t)(nw + j) * S, *v1 = v0 + S, *v2 = v1 + S, *v3 = v2 + S;
        for (int i = 0; i < nw; ++i) {
            const double *li = K + (size_t)i * S;
            double t[4];
            dots4(li, v0, v1, v2, v3, i, t);
            v0[i] = (v0[i] - t[0]) / li[i];
            v1[i] = (v1[i] - t[1]) / li[i];
            v2[i] = (v2[i] - t[2]) / li[i];
            v3[i] = (v3[i] - t[3]) / li[i];
        }
    }
    for (; j < nc; ++j) forward(K, nw, S, K + (size_t)(nw + j) * S);
    for (int j = 0; j < nc; ++j) {
        double *rj = K + (size_t)(nw + j) * S;
        for (int i = 0; i <= j; ++i) rj[nw + i] += dot(rj, K + (size_t)(nw + i) * S, nw);
    }
    return cholesky(K + (size_t)nw * S + nw, nc, S) == 0 ? 0 : -2;
}

/* step <- K^{-1} step with the factors of block_factor: y1 = L^{-1} f,
 * (V'V + e I) dy = g + V'y1, dw = L^{-T} (y1 - V dy); or of lu_factor. */
HOT static void block_solve(const double *K, int S, int nw, double *x) {
    int nc = S - nw;
    forward(K, nw, S, x);
    for (int j = 0; j < nc; ++j) x[nw + j] += dot(K + (size_t)(nw + j) * S, x, nw);
    forward(K + (size_t)nw * S + nw, nc, S, x + nw);
    backward(K + (size_t)nw * S + nw, nc, S, x + nw);
    for (int j = 0; j < nc; ++j) {
        const double *v = K + (size_t)(nw + j) * S;
        double dj = x[nw + j];
        for (int i = 0; i < nw; ++i) x[i] -= v[i] * dj;
    }
    backward(K, nw, S, x);
}

/* The Newton matrix K (S x S, row-major) of the active set at the current iterate:
 * [[N'PN - sum_t alpha J_tt AN_t'AN_t + reg I, C'], [-C, reg_multiplier I]], C the rows of
 * AN on the linear rows, then per bound cone sum_t (Js)_t AN_t: only what block_factor
 * reads, the lower triangles of the two diagonal blocks and -C (complete adds the rest). */
HOT static void assemble(const ccg_polish_problem *p, work_t *W, int nl, int nk, int nb,
                         const double *alpha, const double *sk) {
    const int nw = p->n_w, S = nw + nl + nk, ld = pad8(nw);
    double *K = W->K;
    /* the multiplier block is zero but for its diagonal; every other entry is written */
    for (int i = nw; i < S; ++i) memset(K + (size_t)i * S + nw, 0, sizeof(double) * (size_t)(S - nw));
    /* N'PN - sum over bound rows of alpha J_rr AN_r' AN_r */
    for (int t = 0; t < nb; ++t) {
        int r = W->brows[t];
        W->weight[t] = -alpha[W->bseg[t]] * ((r == p->head[W->bcone[W->bseg[t]]]) ? 1.0 : -1.0);
    }
    /* the lower triangle in tiles of 4 rows x 8 columns over the packed bound rows (their
     * zero padding to ld makes every tile whole: sums held in 8 vector accumulators),
     * written where column <= row < n_w */
    for (int i0 = 0; i0 < nw; i0 += 4) {
        for (int j0 = 0; j0 <= i0 + 3 && j0 < nw; j0 += 8) {
            v4d a00 = splat(0.0), a01 = a00, a10 = a00, a11 = a00;
            v4d a20 = a00, a21 = a00, a30 = a00, a31 = a00;
            for (int t = 0; t < nb; ++t) {
                const double *an = W->Ap + (size_t)t * ld;
                double wt = W->weight[t];
                v4d x0 = load4(an + j0), x1 = load4(an + j0 + 4), f = splat(wt * an[i0]);
                a00 = madd(a00, f, x0);
                a01 = madd(a01, f, x1);
                f = splat(wt * an[i0 + 1]);
                a10 = madd(a10, f, x0);
                a11 = madd(a11, f, x1);
                f = splat(wt * an[i0 + 2]);
                a20 = madd(a20, f, x0);
                a21 = madd(a21, f, x1);
                f = splat(wt * an[i0 + 3]);
                a30 = madd(a30, f, x0);
                a31 = madd(a31, f, x1);
            }
            double acc[4][8];
            v4d sums[4][2] = {{a00, a01}, {a10, a11}, {a20, a21}, {a30, a31}};
            memcpy(acc, sums, sizeof acc);
            for (int ii = 0; ii < 4 && i0 + ii < nw; ++ii) {
                int row = i0 + ii;
                for (int q = 0; q < 8 && j0 + q <= row; ++q)
                    K[(size_t)row * S + j0 + q] = p->NPN[(size_t)row * nw + j0 + q] + acc[ii][q];
            }
        }
    }
    for (int j = 0; j < nl; ++j) {
        const double *an = p->AN + (size_t)W->lin[j] * nw;
        double *row = K + (size_t)(nw + j) * S;
        for (int i = 0; i < nw; ++i) row[i] = -an[i];
    }
    /* -C_k = -sum over the cone's bound rows of (Js)_t AN_t */
    for (int c = 0; c < nk; ++c) memset(K + (size_t)(nw + nl + c) * S, 0, sizeof(double) * nw);
    for (int t = 0; t < nb; ++t) {
        const double *an = W->Ap + (size_t)t * ld;
        double *row = K + (size_t)(nw + nl + W->bseg[t]) * S, f = -sk[t];
        for (int i = 0; i < nw; ++i) row[i] += f * an[i];
    }
    for (int i = 0; i < S; ++i) K[(size_t)i * S + i] += i < nw ? p->reg : p->reg_multiplier;
}

/* The rest of K for lu_factor: the upper triangle of the w block and C' from what assemble
 * wrote. */
static void complete(double *K, int S, int nw) {
    for (int i = 0; i < nw; ++i)
        for (int j = i + 1; j < nw; ++j) K[(size_t)i * S + j] = K[(size_t)j * S + i];
    for (int j = nw; j < S; ++j)
        for (int i = 0; i < nw; ++i) K[(size_t)i * S + j] = -K[(size_t)j * S + i];
}

/* W->step <- K^{-1} W->step with the factorisation of the last assembly. */
static void solve_step(work_t *W, int S, int nw) {
    if (W->blocked) block_solve(W->K, S, nw, W->step);
    else lu_apply(W->K, S, W->piv, W->step);
}

/* Newton on the active set (lin rows with multipliers ylin; bound cones with alpha). */
HOT static int newton(const ccg_polish_problem *p, work_t *W, const double *y0,
                  double *w, double *y) {
    const int nw = p->n_w;
    int nl = 0, nb = 0, nk = 0;
    for (int i = 0; i < p->n_nn; ++i)
        if (W->active[i]) W->lin[nl++] = p->nn[i];
    for (int k = 0; k < p->n_soc; ++k) {
        if (W->cone[k] == CONE_APEX)
            for (int r = p->head[k]; r < p->head[k] + p->dim[k]; ++r) W->lin[nl++] = r;
        else if (W->cone[k] == CONE_BOUND) {
            for (int r = p->head[k]; r < p->head[k] + p->dim[k]; ++r) {
                W->brows[nb] = r;
                W->bseg[nb++] = nk;
            }
            W->bcone[nk++] = k;
        }
    }
    const int S = nw + nl + nk, ld = pad8(nw);
    /* the bound rows of AN packed, each zero-padded to ld (the Newton matrix's tiles) */
    for (int t = 0; t < nb; ++t) {
        double *row = W->Ap + (size_t)t * ld;
        memcpy(row, p->AN + (size_t)W->brows[t] * nw, sizeof(double) * nw);
        memset(row + nw, 0, sizeof(double) * (size_t)(ld - nw));
    }
    double *z = W->z, *sk = W->sk, *alpha = W->alpha, *ylin = W->ylin, *c = W->c;
    for (int j = 0; j < nl; ++j) ylin[j] = y0[W->lin[j]];
    for (int k = 0; k < nk; ++k) {
        int h = p->head[W->bcone[k]];
        double sh = c[h] - dot(p->AN + (size_t)h * nw, w, nw);
        alpha[k] = y0[h] / (sh > 1e-300 ? sh : 1e-300);
    }
    int factored = 0;
    double last = INFINITY, first = 0.0;
    for (int it = 0; it < p->newton_steps; ++it) {
        /* s = c - AN w on the bound rows; sk = J s (+ on heads, - on tails) */
        for (int t = 0; t < nb; ++t) {
            int r = W->brows[t];
            double sr = c[r] - dot(W->Ap + (size_t)t * ld, w, nw);
            sk[t] = (r == p->head[W->bcone[W->bseg[t]]]) ? sr : -sr;
            W->ybase[t] = sr;
        }
        double *F = W->F;
        for (int i = 0; i < nw; ++i) F[i] = dot(p->NPN + (size_t)i * nw, w, nw) + W->g0[i];
        for (int j = 0; j < nl; ++j) {
            const double *an = p->AN + (size_t)W->lin[j] * nw;
            for (int i = 0; i < nw; ++i) F[i] += an[i] * ylin[j];
        }
        for (int t = 0; t < nb; ++t) {
            const double *an = W->Ap + (size_t)t * ld;
            double f = alpha[W->bseg[t]] * sk[t];
            for (int i = 0; i < nw; ++i) F[i] += an[i] * f;
        }
        for (int j = 0; j < nl; ++j) {
            int r = W->lin[j];
            F[nw + j] = c[r] - dot(p->AN + (size_t)r * nw, w, nw);
        }
        for (int k = 0; k < nk; ++k) F[nw + nl + k] = 0.0;
        for (int t = 0; t < nb; ++t) F[nw + nl + W->bseg[t]] += 0.5 * sk[t] * W->ybase[t];
        double res = max_abs(F, S);
        if (!(res == res)) return -1;
        if (res <= p->residual_tol) break;
        if (it == 0) first = res;
        else if (res > DIVERGED * (first > p->residual_tol ? first : p->residual_tol)) return -1;
        for (int i = 0; i < S; ++i) W->step[i] = -F[i];
        if (factored && res <= CHORD_RATE * last) {
            solve_step(W, S, nw);
            last = res;
            if (update(p, W, w, ylin, alpha, nl, nk) <= p->step_tol) break;
            continue;
        }
        last = res;

        if (++W->factors > MAX_FACTORS) return -1;
        assemble(p, W, nl, nk, nb, alpha, sk);
        int blocked = W->lu_only ? -1 : block_factor(W->K, S, nw, W->keep);
        W->blocked = blocked == 0;
        W->lu_only = !W->blocked;
        if (!W->blocked) {
            if (blocked == -2) assemble(p, W, nl, nk, nb, alpha, sk);
            complete(W->K, S, nw);
            if (lu_factor(W->K, S, W->piv) != 0) return -1;
        }
        factored = 1;
        solve_step(W, S, nw);
        double st = update(p, W, w, ylin, alpha, nl, nk);
        if (!(st == st)) return -1;
        if (st <= p->step_tol) break;
    }
    lift(p, W->zp, w, z);
    for (int r = 0; r < p->m; ++r) y[r] = 0.0;
    for (int j = 0; j < nl; ++j) y[W->lin[j]] = ylin[j];
    for (int t = 0; t < nb; ++t) {
        int r = W->brows[t];
        double sr = c[r] - dot(p->AN + (size_t)r * nw, w, nw);
        y[r] = alpha[W->bseg[t]] * ((r == p->head[W->bcone[W->bseg[t]]]) ? sr : -sr);
    }
    stationarity(p, z, y, W->grad);
    for (int e = 0; e < p->n_eq; ++e) y[p->eq[e]] = -dot(p->AEtp + (size_t)e * p->n, W->grad, p->n);
    W->nl = nl; W->nb = nb; W->nk = nk;
    return 0;
}

static void upd(double *cur, double v) {
    if (v != v || *cur != *cur) { *cur = NAN; return; }
    if (v > *cur) *cur = v;
}

/* The four KKT residuals of (z, y) into report[0..3]; returns 1 when all are within tolerance. */
int ccg_kkt(const ccg_polish_problem *p, double *dwork, int *iwork, const double *z,
            const double *y, const double *b, double *report) {
    work_t W;
    carve(p, dwork, iwork, &W, NULL);
    double *s = W.s;
    slack(p, b, z, s);
    double primal = 0.0, dual = 0.0, comp = 0.0, stat = 0.0;
    for (int e = 0; e < p->n_eq; ++e) upd(&primal, fabs(s[p->eq[e]]));
    for (int i = 0; i < p->n_nn; ++i) {
        int r = p->nn[i];
        upd(&primal, -s[r]);
        upd(&dual, -y[r]);
        upd(&comp, fabs(s[r] * y[r]));
    }
    for (int k = 0; k < p->n_soc; ++k) {
        upd(&primal, -gap(p, s, k));
        upd(&dual, -gap(p, y, k));
        int h = p->head[k];
        upd(&comp, fabs(dot(s + h, y + h, p->dim[k])));
    }
    stationarity(p, z, y, W.grad);
    upd(&stat, max_abs(W.grad, p->n));
    double bmax = fmax(1.0, max_abs(b, p->m)), qmax = fmax(1.0, max_abs(p->q, p->n));
    report[0] = primal; report[1] = dual; report[2] = comp; report[3] = stat;
    return primal <= p->tol_primal * bmax && dual <= p->tol_dual && comp <= p->tol_comp &&
           stat <= p->tol_stat * qmax;
}

/*
 * Polish (z0, y0) for right-hand side b into (z, y); report[0..3] the KKT residuals.
 * Returns 1 when the KKT check certifies (z, y), 0 when it does not, -1 when a Newton
 * system is singular or a value is not finite (z, y are then unspecified).
 */
int ccg_polish(const ccg_polish_problem *p, double *dwork, int *iwork, const double *z0,
               const double *y0, const double *b, double *z, double *y, double *report) {
    work_t W;
    carve(p, dwork, iwork, &W, NULL);
    W.factors = 0;
    W.lu_only = 0;
    double *w = W.w, *s = W.s;
    for (int i = 0; i < p->n; ++i) {
        double acc = 0.0;
        for (int e = 0; e < p->n_eq; ++e) acc += p->AEp[(size_t)i * p->n_eq + e] * b[p->eq[e]];
        W.zp[i] = acc;
        W.tmp[i] = z0[i] - acc;
    }
    project(p, W.tmp, w);
    lift(p, W.zp, w, W.z);
    slack(p, b, W.z, s);
    slack(p, b, W.zp, W.c);
    csr_mv(p->P_ptr, p->P_idx, p->P_val, p->n, W.zp, p->q, 1.0, W.tmp);
    project(p, W.tmp, W.g0);
    for (int i = 0; i < p->n_nn; ++i) W.active[i] = s[p->nn[i]] < y0[p->nn[i]];
    for (int k = 0; k < p->n_soc; ++k) {
        int h = p->head[k];
        if (s[h] < gap(p, y0, k)) W.cone[k] = CONE_APEX;
        else if (y0[h] > gap(p, s, k)) W.cone[k] = CONE_BOUND;
        else W.cone[k] = CONE_OFF;
    }
    /* a row joins when violated by more than half the KKT check's primal tolerance, and
     * leaves when its multiplier is negative beyond the check's dual tolerance */
    const double add_tol = fmin(p->active_tol, 0.5 * p->tol_primal * fmax(1.0, max_abs(b, p->m)));
    for (int round = 0; round < p->rounds; ++round) {
        if (newton(p, &W, y0, w, y) != 0) return -1;
        slack(p, b, W.z, s);
        int changed = 0;
        for (int i = 0; i < p->n_nn; ++i) {
            int r = p->nn[i];
            if (W.active[i] && y[r] < -p->tol_dual) { W.active[i] = 0; changed = 1; }
            else if (!W.active[i] && s[r] < -add_tol) { W.active[i] = 1; changed = 1; }
        }
        for (int k = 0; k < p->n_soc; ++k) {
            if (W.cone[k] == CONE_BOUND && y[p->head[k]] < -p->tol_dual) {
                W.cone[k] = CONE_OFF;
                changed = 1;
            }
            else if (W.cone[k] == CONE_OFF && gap(p, s, k) < -add_tol) {
                W.cone[k] = CONE_BOUND;
                changed = 1;
            }
        }
        if (!changed) break;
    }
    memcpy(z, W.z, sizeof(double) * p->n);
    return ccg_kkt(p, dwork, iwork, z, y, b, report);
}

#ifdef CCG_PYTHON_MODULE
/* Built as an extension module so that pip compiles it with the package; the entry
 * points above are called through ctypes, the module itself is empty. */
static struct PyModuleDef ccg_polish_module = {
    PyModuleDef_HEAD_INIT, "_polish",
    "Compiled active-set polish; loaded through ctypes by ccgmpc.runtime.polish.", -1, NULL,
    NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__polish(void) { return PyModule_Create(&ccg_polish_module); }
#endif
