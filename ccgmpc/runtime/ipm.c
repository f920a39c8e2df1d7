/*
 * Compiled dense interior-point solver of ccgmpc.runtime.ipm.
 *
 * The mathematics and the names are those of the Python module docstring
 * (ccgmpc/runtime/ipm.py): the equality rows are eliminated once per problem,
 * z = A_E^+ b_E + N w, which leaves the cone program in w
 *
 *     min 1/2 w'Hw + c'w   s.t.   G w + s = h,   s in K = R+^l x Q^{d_1} x ... ,
 *
 * with h = b_K - Th b_E and c = c0 + Tc b_E, solved by a Mehrotra
 * predictor-corrector method with Nesterov-Todd scaling.  Every Newton system is
 * the dense positive definite  (H + G'W^{-2}G) dw = r  of n_w unknowns, one
 * Cholesky factorisation per iteration.  No allocation (the caller passes the
 * workspace), no global state: one problem may be used from several threads with
 * one workspace each.
 *
 * C API (ABI 3): ccg_ipm_abi, ccg_ipm_dwork, ccg_ipm_solve, ccg_ipm_layout (the
 * struct's layout report, checked against the ctypes mirror at load), ccg_ipm_padded (the
 * row stride of G) and ccg_ipm_padding_is_zero (the zero-padding invariant).  ABI 3
 * replaced ABI 2's field Gt (G' with both dimensions padded) by G (G row by row, each row
 * padded to pad4(n_w)), so that the scaling W^{-1}G and the normal matrix run as vector
 * operations along the rows of G, and added the last two fields early_tol and split (the
 * early stop of a fresh solve, see iterate; early_tol = 0 turns it off).
 *
 * Plain C99: the GCC/Clang vector extension and target_clones are used when present,
 * else the same kernels run on a portable four-double struct.
 */
#ifdef CCG_PYTHON_MODULE
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#endif
#include <math.h>
#include <stddef.h>
#include <string.h>

#include "ccg_common.h"

#define CCG_IPM_ABI 3

/* The problem's fields, in the order of the struct (and of its ctypes mirror in ipm.py). */
#define CCG_IPM_FIELDS(X)                                                                    \
    X(int, n) X(int, m) X(int, n_eq) X(int, n_w) X(int, n_k) X(int, n_nn) X(int, n_soc)       \
    X(const int *, eq)     /* n_eq zero-cone rows of b */                                     \
    X(const int *, krow)   /* n_k rows of b in K order: non-negative rows, then each block */ \
    X(const int *, dim)    /* n_soc sizes (>= 1) of the second-order blocks, in K order */    \
    X(const double *, G)   /* n_k x pad4(n_w): G = A_K N, each row zero-padded */             \
    X(const double *, H)   /* n_w x n_w: N'PN */                                              \
    X(const double *, L0)  /* n_w x n_w: lower Cholesky factor of H + G'G + reg I */          \
    X(const double *, c0)  /* n_w: N'q */                                                     \
    X(const double *, Tc)  /* n_w x n_eq: N'P A_E^+ */                                        \
    X(const double *, Th)  /* n_k x n_eq: A_K A_E^+ */                                        \
    X(const double *, N)   /* n x n_w */                                                      \
    X(const double *, AEp) /* n x n_eq: A_E^+ */                                              \
    X(double, step_fraction) X(double, reg) X(double, diverged) X(double, farkas)            \
    X(int, max_iter)                                                                         \
    X(double, early_tol) /* 0, or the looser tolerance of the early stop (iterate) */        \
    X(double, split)     /* the early stop's margin on the polish's active-set comparisons */

typedef struct {
    CCG_IPM_FIELDS(CCG_DECLARE)
} ccg_ipm_problem;

enum { IPM_SOLVED = 1, IPM_MAX_ITER = 0, IPM_NUMERICAL = -1, IPM_DIVERGED = -2, IPM_FARKAS = -3 };

int ccg_ipm_abi(void) { return CCG_IPM_ABI; }

/* sizeof(ccg_ipm_problem), then the offset and size of each field (ccg_layout). */
size_t ccg_ipm_layout(size_t *out, size_t cap) {
#define CCG_STRUCT ccg_ipm_problem
    const size_t report[] = {sizeof(CCG_STRUCT), CCG_IPM_FIELDS(CCG_OFFSET_SIZE)};
#undef CCG_STRUCT
    return ccg_layout(report, sizeof report / sizeof *report, out, cap);
}

/* The rows of G and of W^{-1}G are padded to a multiple of 4 doubles with zeros, so that
 * the normal matrix's tiles may read whole vectors past column n_w (and discard them). */
static int pad4(int n) { return (n + 3) & ~3; }

int ccg_ipm_padded(int n) { return pad4(n); }

typedef struct {
    double *M, *Gs, *w, *c, *rd, *Hw, *dw;
    double *h, *s, *z, *lam, *rp, *wrp, *rc, *lrc, *ds, *dz, *dsa, *dza, *d, *v, *tmp_k;
    double *eta, *bE, *cls;
} work_t;

/* Points W's arrays into x and returns the doubles they take; with x = NULL (and W = NULL)
 * it only measures, so the layout is the one source of the workspace's size. */
static size_t carve(const ccg_ipm_problem *p, double *x, work_t *W) {
    work_t unused;
    if (W == NULL) W = &unused;
    size_t nw = (size_t)p->n_w, kp = (size_t)p->n_k, nwp = (size_t)pad4(p->n_w);
    struct { double **at; size_t n; } parts[] = {
        {&W->M, nw * nw}, {&W->Gs, (size_t)p->n_k * nwp},
        {&W->w, nw}, {&W->c, nw}, {&W->rd, nw}, {&W->Hw, nw}, {&W->dw, nw},
        {&W->h, kp}, {&W->s, kp}, {&W->z, kp}, {&W->lam, kp}, {&W->rp, kp}, {&W->wrp, kp},
        {&W->rc, kp}, {&W->lrc, kp}, {&W->ds, kp}, {&W->dz, kp}, {&W->dsa, kp},
        {&W->dza, kp}, {&W->d, kp}, {&W->v, kp}, {&W->tmp_k, kp},
        {&W->eta, (size_t)p->n_soc}, {&W->bE, (size_t)p->n_eq},
        {&W->cls, (size_t)(p->n_nn + p->n_soc)},
    };
    size_t used = 0;
    for (size_t i = 0; i < sizeof parts / sizeof *parts; ++i) {
        *parts[i].at = x ? x + used : NULL;
        used += parts[i].n;
    }
    return used;
}

size_t ccg_ipm_dwork(const ccg_ipm_problem *p) { return carve(p, NULL, NULL); }

/* 1 when the padding of the rows of G and of W^{-1}G (in the workspace) past column n_w
 * is zero, else 0 (the normal matrix's tiles read it and discard what they read; nothing
 * ever writes there).  The workspace is only read. */
int ccg_ipm_padding_is_zero(const ccg_ipm_problem *p, double *work) {
    work_t W;
    carve(p, work, &W);
    int nw = p->n_w, nwp = pad4(p->n_w);
    for (int i = 0; i < p->n_k; ++i)
        for (int a = nw; a < nwp; ++a)
            if (p->G[(size_t)i * nwp + a] != 0.0 || W.Gs[(size_t)i * nwp + a] != 0.0) return 0;
    return 1;
}

/* The four-double vector v4d and its operations: ccg_common.h. */

/* a'b for any n. */
INLINE double dot(const double *a, const double *b, int n) {
    v4d s0 = splat(0.0);
    int i = 0;
    for (; i + 4 <= n; i += 4) s0 = madd(s0, load4(a + i), load4(b + i));
    double t = hsum(s0);
    for (; i < n; ++i) t += a[i] * b[i];
    return t;
}

/* out = M v (+ add) for M row-major rows x cols (row stride ld). */
INLINE void gemv(const double *M, int rows, int cols, int ld, const double *v, const double *add,
                 double *out) {
    for (int r = 0; r < rows; ++r)
        out[r] = dot(M + (size_t)r * ld, v, cols) + (add ? add[r] : 0.0);
}

/* out = R v, out_r = R_r' v over the first n columns of the rows R_r of stride ld (G w
 * from G, or W^{-1}G dw from its rows). */
INLINE void rows_v(const double *R, int rows, int n, int ld, const double *v, double *out) {
    for (int r = 0; r < rows; ++r) out[r] = dot(R + (size_t)r * ld, v, n);
}

/* out = R' y = sum_r y_r R_r over the first n columns of the rows R_r of stride ld (G'z
 * from G, or (W^{-1}G)' r from its rows): two rows per pass, vectors along the row. */
INLINE void rows_t_y(const double *R, int rows, int n, int ld, const double *y, double *out) {
    memset(out, 0, sizeof(double) * n);
    int r = 0;
    for (; r + 2 <= rows; r += 2) {
        const double *g0 = R + (size_t)r * ld, *g1 = g0 + ld;
        double y0 = y[r], y1 = y[r + 1];
        v4d v0 = splat(y0), v1 = splat(y1);
        int a = 0;
        for (; a + 4 <= n; a += 4) store4(out + a, madd(madd(load4(out + a), v0, load4(g0 + a)), v1, load4(g1 + a)));
        for (; a < n; ++a) out[a] += y0 * g0[a] + y1 * g1[a];
    }
    for (; r < rows; ++r) {
        const double *g = R + (size_t)r * ld;
        double yr = y[r];
        v4d vr = splat(yr);
        int a = 0;
        for (; a + 4 <= n; a += 4) store4(out + a, madd(load4(out + a), vr, load4(g + a)));
        for (; a < n; ++a) out[a] += yr * g[a];
    }
}

/* The blocks of K: the n_nn non-negative rows first, then second-order block k of
 * p->dim[k] rows from row o on.  Every operation on K below is its non-negative part and
 * one call per block of the per-cone helper soc_<operation>. */
#define FOR_EACH_SOC(p, k, o) for (int k = 0, o = (p)->n_nn; k < (p)->n_soc; o += (p)->dim[k], ++k)

/* u'Jv = u0 v0 - u1'v1 for one block of d rows. */
INLINE double soc_jdot(const double *u, const double *v, int d) {
    return u[0] * v[0] - dot(u + 1, v + 1, d - 1);
}

/* The Nesterov-Todd scaling of one block at (s, z): v (v'Jv = 1) and eta with
 * W = eta (2vv' - J), and lam = W z; -1 when s or z is not inside Q^d. */
INLINE int soc_scaling(const double *s, const double *z, int d, double *v, double *eta,
                       double *lam) {
    double ss = soc_jdot(s, s, d), zz = soc_jdot(z, z, d);
    if (!(s[0] > 0.0 && z[0] > 0.0 && ss > 0.0 && zz > 0.0)) return -1;
    double sn = sqrt(ss), zn = sqrt(zz);
    double sz = (s[0] * z[0] + dot(s + 1, z + 1, d - 1)) / (sn * zn);
    double gamma = sqrt(0.5 * (1.0 + sz));
    v[0] = (s[0] / sn + z[0] / zn) / (2.0 * gamma);
    for (int i = 1; i < d; ++i) v[i] = (s[i] / sn - z[i] / zn) / (2.0 * gamma);
    double nv = sqrt(2.0 * (v[0] + 1.0));
    v[0] = (v[0] + 1.0) / nv;
    for (int i = 1; i < d; ++i) v[i] /= nv;
    *eta = sqrt(sn / zn);
    double t = dot(v, z, d);
    lam[0] = *eta * (2.0 * v[0] * t - z[0]);
    for (int i = 1; i < d; ++i) lam[i] = *eta * (2.0 * v[i] * t + z[i]);
    return 0;
}

/* out = W x (inverse = 0) or W^{-1} x = (2 Jvv'J - J) x / eta for one block. */
INLINE void soc_scale(const double *v, double eta, const double *x, int d, double *out,
                      int inverse) {
    double t = inverse ? soc_jdot(v, x, d) : dot(v, x, d), e = inverse ? 1.0 / eta : eta;
    double sign = inverse ? -1.0 : 1.0;
    out[0] = e * (2.0 * v[0] * t - x[0]);
    for (int i = 1; i < d; ++i) out[i] = e * (sign * 2.0 * v[i] * t + x[i]);
}

/* out = u o v = (u'v, u0 v1 + v0 u1) for one block. */
INLINE void soc_arrow(const double *u, const double *v, int d, double *out) {
    double head = dot(u, v, d);
    for (int i = 1; i < d; ++i) out[i] = u[0] * v[i] + v[0] * u[i];
    out[0] = head;
}

/* out = l \ r, the x with l o x = r, for one block. */
INLINE void soc_arrow_solve(const double *l, const double *r, int d, double *out) {
    double x0 = soc_jdot(l, r, d) / soc_jdot(l, l, d);
    out[0] = x0;
    for (int i = 1; i < d; ++i) out[i] = (r[i] - x0 * l[i]) / l[0];
}

/* The largest a <= bound with u + a d in Q^d for u inside: the smallest positive root of
 * (u + a d)'J(u + a d) = a^2 qa + 2 a qb + qc, qc / (-qb + sqrt(qb^2 - qa qc)), which
 * exists when qa < 0 or qb < 0.  The discriminant is clamped at 0: a ray through the apex
 * (every ray of a block of size 1) has qb^2 = qa qc exactly, and rounding must not turn
 * that into "no root" (a clamped one only shortens the step). */
INLINE double soc_max_step(const double *u, const double *dd, int d, double bound) {
    double qa = soc_jdot(dd, dd, d), qb = soc_jdot(u, dd, d), qc = soc_jdot(u, u, d);
    if (qa < 0.0 || qb < 0.0) {
        double r = qc / (-qb + sqrt(fmax(qb * qb - qa * qc, 0.0)));
        if (r < bound) return r;
    }
    return bound;
}

/* The Nesterov-Todd scaling at (s, z) (module docstring): d = sqrt(s/z) on the
 * non-negative rows, soc_scaling per block; lam = W z.  Returns 0, or -1 when s or z has
 * left the interior. */
INLINE int scaling(const ccg_ipm_problem *p, work_t *W) {
    const double *s = W->s, *z = W->z;
    for (int i = 0; i < p->n_nn; ++i) {
        if (!(s[i] > 0.0 && z[i] > 0.0)) return -1;
        W->d[i] = sqrt(s[i] / z[i]);
        W->lam[i] = sqrt(s[i] * z[i]);
    }
    FOR_EACH_SOC(p, k, o) {
        if (soc_scaling(s + o, z + o, p->dim[k], W->v + o, W->eta + k, W->lam + o) < 0)
            return -1;
    }
    return 0;
}

/* out = W^{-1} x (inverse = 0: out = W x). */
INLINE void scale(const ccg_ipm_problem *p, const work_t *W, const double *x, double *out,
                  int inverse) {
    for (int i = 0; i < p->n_nn; ++i) out[i] = inverse ? x[i] / W->d[i] : x[i] * W->d[i];
    FOR_EACH_SOC(p, k, o) soc_scale(W->v + o, W->eta[k], x + o, p->dim[k], out + o, inverse);
}

/* Gs = W^{-1} G, row by row over the first n_w columns: row i / d_i on the non-negative
 * rows; on a block k of rows o..o+d-1, W^{-1} = (2 Jv v'J - J) / eta, so with
 * t = G_k' J v (one pass over the block's rows) row j is (2 (Jv)_j t - J_jj G_j) / eta,
 * (Jv)_0 = v_0, (Jv)_j = -v_j, J_00 = 1, J_jj = -1. */
INLINE void scale_rows(const ccg_ipm_problem *p, work_t *W) {
    int nw = p->n_w, nwp = pad4(p->n_w), n4 = nw & ~3;
    for (int i = 0; i < p->n_nn; ++i) {
        const double *g = p->G + (size_t)i * nwp;
        double *out = W->Gs + (size_t)i * nwp, e = 1.0 / W->d[i];
        v4d ve = splat(e);
        for (int a = 0; a < n4; a += 4) store4(out + a, mul4(ve, load4(g + a)));
        for (int a = n4; a < nw; ++a) out[a] = e * g[a];
    }
    FOR_EACH_SOC(p, k, o) {
        int d = p->dim[k];
        const double *v = W->v + o, *g = p->G + (size_t)o * nwp;
        double *out = W->Gs + (size_t)o * nwp, e = 1.0 / W->eta[k];
        for (int a = 0; a < n4; a += 4) {
            v4d t = mul4(splat(v[0]), load4(g + a));
            for (int j = 1; j < d; ++j) t = madd(t, splat(-v[j]), load4(g + (size_t)j * nwp + a));
            for (int j = 0; j < d; ++j) {
                const double *gj = g + (size_t)j * nwp;
                double cj = 2.0 * e * (j ? -v[j] : v[0]), sj = j ? e : -e;
                store4(out + (size_t)j * nwp + a, madd(mul4(splat(cj), t), splat(sj), load4(gj + a)));
            }
        }
        for (int a = n4; a < nw; ++a) {
            double t = v[0] * g[a];
            for (int j = 1; j < d; ++j) t -= v[j] * g[(size_t)j * nwp + a];
            for (int j = 0; j < d; ++j) {
                double cj = 2.0 * e * (j ? -v[j] : v[0]), sj = j ? e : -e;
                out[(size_t)j * nwp + a] = cj * t + sj * g[(size_t)j * nwp + a];
            }
        }
    }
}

/* out = u o v (the Jordan product: u_i v_i, and soc_arrow per block). */
INLINE void arrow(const ccg_ipm_problem *p, const double *u, const double *v, double *out) {
    for (int i = 0; i < p->n_nn; ++i) out[i] = u[i] * v[i];
    FOR_EACH_SOC(p, k, o) soc_arrow(u + o, v + o, p->dim[k], out + o);
}

/* out = lam \ r, the x with lam o x = r. */
INLINE void arrow_solve(const ccg_ipm_problem *p, const double *lam, const double *r,
                        double *out) {
    for (int i = 0; i < p->n_nn; ++i) out[i] = r[i] / lam[i];
    FOR_EACH_SOC(p, k, o) soc_arrow_solve(lam + o, r + o, p->dim[k], out + o);
}

/* The largest a with u + a d in K, for u in int K (HUGE_VAL when unbounded). */
INLINE double max_step(const ccg_ipm_problem *p, const double *u, const double *dd) {
    double a = HUGE_VAL;
    for (int i = 0; i < p->n_nn; ++i)
        if (dd[i] < 0.0 && -u[i] / dd[i] < a) a = -u[i] / dd[i];
    FOR_EACH_SOC(p, k, o) a = soc_max_step(u + o, dd + o, p->dim[k], a);
    return a;
}

/* v += t e for the identity e of K (1 on the non-negative rows and on every block's head). */
INLINE void add_identity(const ccg_ipm_problem *p, double *v, double t) {
    for (int i = 0; i < p->n_nn; ++i) v[i] += t;
    FOR_EACH_SOC(p, k, o) v[o] += t;
}

/* v += (1 + t) e unless v is inside K by a margin, t = its largest violation. */
INLINE void shift_into_cone(const ccg_ipm_problem *p, double *v) {
    double t = -HUGE_VAL;
    for (int i = 0; i < p->n_nn; ++i) t = fmax(t, -v[i]);
    FOR_EACH_SOC(p, k, o) t = fmax(t, -soc_gap(v + o, p->dim[k]));
    if (t >= -1e-8) add_identity(p, v, 1.0 + t);
}

/* In-place lower Cholesky factor of the n x n row-major M; -1 unless positive definite.
 * Column j of L is computed four rows at a time (each row's dot product with row j summed
 * as dot() sums it, so the factor is that of the one-row loop). */
INLINE int cholesky(double *M, int n) {
    for (int j = 0; j < n; ++j) {
        double *rj = M + (size_t)j * n;
        double djj = rj[j] - dot(rj, rj, j);
        if (!(djj > 0.0)) return -1;
        double ljj = sqrt(djj), inv = 1.0 / ljj;
        rj[j] = ljj;
        int i = j + 1, j4 = j & ~3;
        for (; i + 4 <= n; i += 4) {
            double *r0 = M + (size_t)i * n, *r1 = r0 + n, *r2 = r1 + n, *r3 = r2 + n;
            v4d s[4];
            madd4_rows(rj, r0, r1, r2, r3, j4, s);
            double t0 = hsum(s[0]), t1 = hsum(s[1]), t2 = hsum(s[2]), t3 = hsum(s[3]);
            for (int k = j4; k < j; ++k) {
                t0 += r0[k] * rj[k];
                t1 += r1[k] * rj[k];
                t2 += r2[k] * rj[k];
                t3 += r3[k] * rj[k];
            }
            r0[j] = (r0[j] - t0) * inv;
            r1[j] = (r1[j] - t1) * inv;
            r2[j] = (r2[j] - t2) * inv;
            r3[j] = (r3[j] - t3) * inv;
        }
        for (; i < n; ++i) {
            double *ri = M + (size_t)i * n;
            ri[j] = (ri[j] - dot(ri, rj, j)) * inv;
        }
    }
    return 0;
}

/* x = (L L')^{-1} x for the lower factor L (row-major): forward by rows, then L' x = y
 * backward by the rows of L (x_i = y_i / L_ii, then y_j -= L_ij x_i for j < i). */
INLINE void chol_solve(const double *L, int n, double *x) {
    for (int i = 0; i < n; ++i) x[i] = (x[i] - dot(L + (size_t)i * n, x, i)) / L[(size_t)i * n + i];
    for (int i = n - 1; i >= 0; --i) {
        const double *li = L + (size_t)i * n;
        double xi = x[i] / li[i];
        x[i] = xi;
        v4d m = splat(-xi);
        int j = 0;
        for (; j + 4 <= i; j += 4) store4(x + j, madd(load4(x + j), m, load4(li + j)));
        for (; j < i; ++j) x[j] -= li[j] * xi;
    }
}

/* The rows x (4 vec) tile of Gs'Gs at rows r..r+rows-1, columns c..c+4 vec-1 (rows = 1..4,
 * vec = 1 or 2), over the n_k rows of Gs (stride ld): written to M (plus H) where
 * column <= row.  Every entry is the same sum, in the same order, whatever tile holds it. */
#define NORMAL_TILE(rows, vec)                                                               \
    do {                                                                                     \
        v4d acc[rows][vec];                                                                  \
        for (int ii = 0; ii < (rows); ++ii)                                                  \
            for (int jj = 0; jj < (vec); ++jj) acc[ii][jj] = splat(0.0);                      \
        for (int i = 0; i < nk; ++i) {                                                       \
            const double *g = R + (size_t)i * ld;                                            \
            v4d x[vec];                                                                      \
            for (int jj = 0; jj < (vec); ++jj) x[jj] = load4(g + c + 4 * jj);                \
            for (int ii = 0; ii < (rows); ++ii) {                                            \
                v4d gr = splat(g[r + ii]);                                                   \
                for (int jj = 0; jj < (vec); ++jj) acc[ii][jj] = madd(acc[ii][jj], gr, x[jj]); \
            }                                                                                \
        }                                                                                    \
        for (int ii = 0; ii < (rows); ++ii)                                                  \
            for (int jj = 0; jj < (vec); ++jj) {                                             \
                double lane[4];                                                              \
                memcpy(lane, &acc[ii][jj], sizeof lane);                                     \
                for (int q = 0; q < 4; ++q) {                                                \
                    int row = r + ii, col = c + 4 * jj + q;                                  \
                    if (col <= row)                                                          \
                        W->M[(size_t)row * nw + col] = p->H[(size_t)row * nw + col] + lane[q]; \
                }                                                                            \
            }                                                                                \
    } while (0)

/* The tiles of rows r..r+rows-1 (rows = 1..4) up to their last column r+rows-1: 8 columns
 * wide, 4 where no more than 4 columns are left (or 8 would pass the padded row). */
#define NORMAL_ROWS(rows)                                                                    \
    for (int c = 0; c <= r + (rows) - 1; c += 8) {                                           \
        if (r + (rows) - c <= 4 || c + 8 > ld)                                               \
            NORMAL_TILE(rows, 1);                                                            \
        else                                                                                 \
            NORMAL_TILE(rows, 2);                                                            \
    }

/* M = H + Gs'Gs + reg I (lower triangle) for Gs = W^{-1}G: tiles of 4 rows x 8 columns,
 * each a sum over the rows of Gs of four broadcasts times two vectors, eight vector
 * accumulators; 4 columns wide at the diagonal where 4 reach it, and the last rows of n_w
 * in a tile of their own height, so that no tile lies above the diagonal or below row
 * n_w.  Columns past n_w (the zero padding) are read and discarded. */
INLINE void normal_matrix(const ccg_ipm_problem *p, work_t *W) {
    int nw = p->n_w, nk = p->n_k, ld = pad4(p->n_w);
    const double *R = W->Gs;
    int r = 0;
    for (; r + 4 <= nw; r += 4) NORMAL_ROWS(4)
    switch (nw - r) {
    case 3: NORMAL_ROWS(3) break;
    case 2: NORMAL_ROWS(2) break;
    case 1: NORMAL_ROWS(1) break;
    default: break;
    }
    for (int a = 0; a < nw; ++a) W->M[(size_t)a * nw + a] += p->reg;
}

/* One Newton direction for the complementarity right-hand side rc (module docstring):
 * lrc = lam \ rc, (H + G'W^{-2}G) dw = -rd - Gs' (W^{-1} rp + lrc),
 * dz = Gs dw + W^{-1} rp + lrc (scaled), ds = lrc - dz (scaled), Gs = W^{-1}G. */
INLINE void newton(const ccg_ipm_problem *p, work_t *W, const double *rc, double *ds,
                   double *dz) {
    int nw = p->n_w, nk = p->n_k, ld = pad4(p->n_w);
    arrow_solve(p, W->lam, rc, W->lrc);
    for (int i = 0; i < nk; ++i) W->tmp_k[i] = W->wrp[i] + W->lrc[i];
    rows_t_y(W->Gs, nk, nw, ld, W->tmp_k, W->dw);
    for (int a = 0; a < nw; ++a) W->dw[a] = -W->rd[a] - W->dw[a];
    chol_solve(W->M, nw, W->dw);
    rows_v(W->Gs, nk, nw, ld, W->dw, dz);
    for (int i = 0; i < nk; ++i) {
        dz[i] += W->tmp_k[i];
        ds[i] = W->lrc[i] - dz[i];
    }
}

/* CVXOPT's start: (H + G'G) w = -c + G'h, s = h - G w, z = -s, each shifted into K. */
INLINE void start(const ccg_ipm_problem *p, work_t *W) {
    int nw = p->n_w, nk = p->n_k, ld = pad4(p->n_w);
    rows_t_y(p->G, nk, nw, ld, W->h, W->w);
    for (int a = 0; a < nw; ++a) W->w[a] = -W->c[a] + W->w[a];
    chol_solve(p->L0, nw, W->w);
    rows_v(p->G, nk, nw, ld, W->w, W->s);
    for (int i = 0; i < nk; ++i) {
        W->s[i] = W->h[i] - W->s[i];
        W->z[i] = -W->s[i];
    }
    shift_into_cone(p, W->s);
    shift_into_cone(p, W->z);
}

/* Residuals rd = H w + c + G'z and rp = G w + s - h; returns 1 when converged, -1 when z
 * is a Farkas direction: z in K, h'z < 0 and |G'z|_inf <= farkas |h'z|, so that every
 * feasible w has |w|_1 >= 1/farkas (0 <= s'z = h'z - w'G'z); else 0. */
INLINE int residuals(const ccg_ipm_problem *p, work_t *W, double hn, double cn, double t,
                     double *info, int *loose) {
    int nw = p->n_w, nk = p->n_k, ld = pad4(p->n_w);
    gemv(p->H, nw, nw, nw, W->w, NULL, W->Hw);
    rows_t_y(p->G, nk, nw, ld, W->z, W->rd);
    for (int a = 0; a < nw; ++a) W->rd[a] = W->Hw[a] + W->c[a] + W->rd[a];
    rows_v(p->G, nk, nw, ld, W->w, W->rp);
    for (int i = 0; i < nk; ++i) W->rp[i] += W->s[i] - W->h[i];
    double gap = dot(W->s, W->z, nk);
    double pobj = 0.5 * dot(W->w, W->Hw, nw) + dot(W->c, W->w, nw);
    info[1] = max_abs(W->rp, nk) / hn;
    info[2] = max_abs(W->rd, nw) / cn;
    info[3] = gap;
    if (info[1] <= t && info[2] <= t && (gap <= t || gap <= t * fabs(pobj))) return 1;
    double e = p->early_tol;
    *loose = info[1] <= e && info[2] <= e && (gap <= e || gap <= e * fabs(pobj));
    double hz = dot(W->h, W->z, nk), gz = 0.0;
    for (int a = 0; a < nw; ++a) gz = fmax(gz, fabs(W->rd[a] - W->Hw[a] - W->c[a]));
    return hz < 0.0 && gz <= p->farkas * -hz ? -1 : 0;
}

/* a < b with the margin k >= 1: a k < b for a >= 0; for a < 0, b >= 0 or a < b k. */
INLINE int clearly_less(double a, double b, double k) {
    return a >= 0.0 ? a * k < b : (b >= 0.0 || a < b * k);
}

/* 1 when a < b with the margin k, 0 when b < a with it, -1 when neither (or a NaN). */
INLINE int side(double a, double b, double k) {
    return clearly_less(a, b, k) ? 1 : clearly_less(b, a, k) ? 0 : -1;
}

/* The active set the polish reads off this iterate (polish.c, ccg_polish: its slack is
 * b - A z, here s' = h - G w = s - rp, its duals are z): a non-negative row is active when
 * s'_i < z_i; a block is at the apex when s'_0 < gap(z), else on the boundary when
 * z_0 > gap(s').  Writes the classes (1 active / 0 not; 1 apex, 2 boundary, 0 neither) to
 * cls and returns 1 when every comparison holds with the margin `split`, -1 when one
 * does not; *same says whether the classes equal those cls held. */
INLINE int active_set(const ccg_ipm_problem *p, work_t *W, int *same) {
    double k = p->split, *sp = W->tmp_k;
    for (int i = 0; i < p->n_k; ++i) sp[i] = W->s[i] - W->rp[i];
    *same = 1;
    for (int i = 0; i < p->n_nn; ++i) {
        int c = side(sp[i], W->z[i], k);
        if (c < 0) return -1;
        *same &= W->cls[i] == (double)c;
        W->cls[i] = c;
    }
    FOR_EACH_SOC(p, b, o) {
        int d = p->dim[b], c = side(sp[o], soc_gap(W->z + o, d), k);
        if (c < 0) return -1;
        if (c == 0) {
            c = side(soc_gap(sp + o, d), W->z[o], k);
            if (c < 0) return -1;
            c = 2 * c;
        }
        *same &= W->cls[p->n_nn + b] == (double)c;
        W->cls[p->n_nn + b] = c;
    }
    return 1;
}

/* The iteration (module docstring) to tolerance t, from the start or (resume) from the
 * iterate left in W; returns the status and leaves the iterate in W. */
HOT static int iterate(const ccg_ipm_problem *p, work_t *W, double t, int resume,
                       double *info) {
    int nw = p->n_w, nk = p->n_k, nu = p->n_nn + p->n_soc;
    double hn = fmax(1.0, max_abs(W->h, nk)), cn = fmax(1.0, max_abs(W->c, nw));
    int early = !resume && p->early_tol > 0.0, readable = 0;
    if (!resume) start(p, W);
    for (int it = 0;; ++it) {
        info[0] = it;
        int loose = 0, same = 0;
        int verdict = residuals(p, W, hn, cn, t, info, &loose);
        if (verdict) return verdict > 0 ? IPM_SOLVED : IPM_FARKAS;
        /* the early stop: converged to early_tol, and the active set the polish reads off
         * is clear by the margin and the same as at the previous iterate */
        if (early && loose) {
            int was = readable;
            readable = active_set(p, W, &same) > 0;
            if (readable && was && same) return IPM_SOLVED;
        } else {
            readable = 0;
        }
        if (it == p->max_iter) return IPM_MAX_ITER;
        if (!(max_abs(W->w, nw) <= p->diverged)) return IPM_DIVERGED;
        if (scaling(p, W) < 0) return IPM_NUMERICAL;
        scale_rows(p, W);
        normal_matrix(p, W);
        if (cholesky(W->M, nw) < 0) return IPM_NUMERICAL;
        scale(p, W, W->rp, W->wrp, 1);
        double mu = info[3] / nu;
        /* predictor: rc = -lam o lam */
        arrow(p, W->lam, W->lam, W->rc);
        for (int i = 0; i < nk; ++i) W->rc[i] = -W->rc[i];
        newton(p, W, W->rc, W->dsa, W->dza);
        double a = fmin(1.0, fmin(max_step(p, W->lam, W->dsa), max_step(p, W->lam, W->dza)));
        double num = 0.0;
        for (int i = 0; i < nk; ++i)
            num += (W->lam[i] + a * W->dsa[i]) * (W->lam[i] + a * W->dza[i]);
        double ratio = num / info[3], sigma = ratio * ratio * ratio;
        /* corrector: rc = -lam o lam - dsa o dza + sigma mu e */
        arrow(p, W->dsa, W->dza, W->rc);
        arrow(p, W->lam, W->lam, W->tmp_k);
        for (int i = 0; i < nk; ++i) W->rc[i] = -W->rc[i] - W->tmp_k[i];
        add_identity(p, W->rc, sigma * mu);
        newton(p, W, W->rc, W->ds, W->dz);
        a = fmin(1.0, p->step_fraction * fmin(max_step(p, W->lam, W->ds), max_step(p, W->lam, W->dz)));
        for (int j = 0; j < nw; ++j) W->w[j] += a * W->dw[j];
        scale(p, W, W->ds, W->dsa, 0);
        scale(p, W, W->dz, W->dza, 1);
        for (int i = 0; i < nk; ++i) {
            W->s[i] += a * W->dsa[i];
            W->z[i] += a * W->dza[i];
        }
    }
}

/* Solve for b to tolerance tol; writes z (n) and y (m, Clarabel row order, zero on the
 * equality rows) and info = (iterations, scaled primal residual, scaled dual residual, gap).
 * With resume != 0 the iteration continues from the iterate of the previous call with the
 * same b and workspace (to a tighter tol) instead of starting afresh.  Returns
 * IPM_SOLVED, IPM_MAX_ITER, IPM_NUMERICAL (a point left K or a system was not positive
 * definite), IPM_DIVERGED (|w| past `diverged`) or IPM_FARKAS (z is a Farkas direction:
 * no feasible point within |w|_1 < 1/farkas; see residuals).
 * The workspace must be zero on entry to the first call (its padding stays zero). */
int ccg_ipm_solve(const ccg_ipm_problem *p, double *work, const double *b, double *z_out,
                  double *y_out, double *info, double tol, int resume) {
    work_t W;
    carve(p, work, &W);
    int nw = p->n_w, nk = p->n_k;
    for (int j = 0; j < p->n_eq; ++j) W.bE[j] = b[p->eq[j]];
    gemv(p->Tc, nw, p->n_eq, p->n_eq, W.bE, p->c0, W.c);
    gemv(p->Th, nk, p->n_eq, p->n_eq, W.bE, NULL, W.h);
    for (int i = 0; i < nk; ++i) W.h[i] = b[p->krow[i]] - W.h[i];
    int status = iterate(p, &W, tol, resume, info);
    gemv(p->AEp, p->n, p->n_eq, p->n_eq, W.bE, NULL, z_out);
    for (int r = 0; r < p->n; ++r) z_out[r] += dot(p->N + (size_t)r * nw, W.w, nw);
    memset(y_out, 0, sizeof(double) * p->m);
    for (int i = 0; i < nk; ++i) y_out[p->krow[i]] = W.z[i];
    return status;
}

#ifdef CCG_PYTHON_MODULE
/* Built as an extension module so that pip compiles it with the package; the entry
 * points above are called through ctypes, the module itself is empty. */
static struct PyModuleDef ccg_ipm_module = {
    PyModuleDef_HEAD_INIT, "_ipm",
    "Compiled dense interior-point solver; loaded through ctypes by ccgmpc.runtime.ipm.", -1,
    NULL, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__ipm(void) { return PyModule_Create(&ccg_ipm_module); }
#endif
