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
 */
#ifdef CCG_PYTHON_MODULE
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#endif
#include <math.h>
#include <stddef.h>
#include <string.h>

#include "ccg_common.h"

#define CCG_IPM_ABI 2

typedef struct {
    int n, m, n_eq, n_w, n_k, n_nn, n_soc;
    const int *eq;     /* n_eq zero-cone rows of b */
    const int *krow;   /* n_k rows of b in K order: non-negative rows, then each block */
    const int *dim;    /* n_soc sizes of the second-order blocks, in K order */
    const double *Gt;  /* pad4(n_w) x pad4(n_k): G' = (A_K N)', zero-padded */
    const double *H;   /* n_w x n_w: N'PN */
    const double *L0;  /* n_w x n_w: lower Cholesky factor of H + G'G + reg I */
    const double *c0;  /* n_w: N'q */
    const double *Tc;  /* n_w x n_eq: N'P A_E^+ */
    const double *Th;  /* n_k x n_eq: A_K A_E^+ */
    const double *N;   /* n x n_w */
    const double *AEp; /* n x n_eq: A_E^+ */
    double step_fraction, reg, diverged, farkas;
    int max_iter;
} ccg_ipm_problem;

enum { IPM_SOLVED = 1, IPM_MAX_ITER = 0, IPM_NUMERICAL = -1, IPM_DIVERGED = -2, IPM_FARKAS = -3 };

int ccg_ipm_abi(void) { return CCG_IPM_ABI; }

/* Rows of G' and of W^{-1}G' are padded to a multiple of 4 doubles (and their number to a
 * multiple of 4 rows) with zeros, so that the vector kernels need no tail. */
static int pad4(int n) { return (n + 3) & ~3; }

typedef struct {
    double *M, *Ght, *w, *c, *rd, *Hw, *dw;
    double *h, *s, *z, *lam, *rp, *wrp, *rc, *lrc, *ds, *dz, *dsa, *dza, *d, *v, *tmp_k;
    double *eta, *bE;
} work_t;

/* Points W's arrays into x and returns the doubles they take; with x = NULL (and W = NULL)
 * it only measures, so the layout is the one source of the workspace's size. */
static size_t carve(const ccg_ipm_problem *p, double *x, work_t *W) {
    work_t unused;
    if (W == NULL) W = &unused;
    size_t nw = (size_t)p->n_w, kp = (size_t)pad4(p->n_k);
    struct { double **at; size_t n; } parts[] = {
        {&W->M, nw * nw}, {&W->Ght, (size_t)pad4(p->n_w) * kp},
        {&W->w, nw}, {&W->c, nw}, {&W->rd, nw}, {&W->Hw, nw}, {&W->dw, nw},
        {&W->h, kp}, {&W->s, kp}, {&W->z, kp}, {&W->lam, kp}, {&W->rp, kp}, {&W->wrp, kp},
        {&W->rc, kp}, {&W->lrc, kp}, {&W->ds, kp}, {&W->dz, kp}, {&W->dsa, kp},
        {&W->dza, kp}, {&W->d, kp}, {&W->v, kp}, {&W->tmp_k, kp},
        {&W->eta, (size_t)p->n_soc}, {&W->bE, (size_t)p->n_eq},
    };
    size_t used = 0;
    for (size_t i = 0; i < sizeof parts / sizeof *parts; ++i) {
        *parts[i].at = x ? x + used : NULL;
        used += parts[i].n;
    }
    return used;
}

size_t ccg_ipm_dwork(const ccg_ipm_problem *p) { return carve(p, NULL, NULL); }

#define INLINE static inline __attribute__((always_inline))
#pragma GCC diagnostic ignored "-Wpsabi" /* v4d never crosses a call: all users inline */

/* Four doubles; loads through memcpy, so no alignment is assumed. */
typedef double v4d __attribute__((vector_size(32)));

INLINE v4d load4(const double *x) {
    v4d v;
    memcpy(&v, x, sizeof v);
    return v;
}

INLINE double hsum(v4d v) { return (v[0] + v[1]) + (v[2] + v[3]); }

/* a'b for n a multiple of 4 (padded rows). */
INLINE double dot4(const double *a, const double *b, int n) {
    v4d s0 = {0.0, 0.0, 0.0, 0.0}, s1 = s0;
    int i = 0;
    for (; i + 8 <= n; i += 8) {
        s0 += load4(a + i) * load4(b + i);
        s1 += load4(a + i + 4) * load4(b + i + 4);
    }
    if (i < n) s0 += load4(a + i) * load4(b + i);
    return hsum(s0 + s1);
}

/* a'b for any n. */
INLINE double dot(const double *a, const double *b, int n) {
    v4d s0 = {0.0, 0.0, 0.0, 0.0};
    int i = 0;
    for (; i + 4 <= n; i += 4) s0 += load4(a + i) * load4(b + i);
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

/* out = R' v for the n_w rows R of length kp (G v from G', or W^{-1}G v from its rows). */
INLINE void rows_t_v(const double *R, int nw, int kp, const double *v, double *out) {
    memset(out, 0, sizeof(double) * kp);
    for (int a = 0; a < nw; ++a) {
        const double *g = R + (size_t)a * kp;
        v4d va = {v[a], v[a], v[a], v[a]};
        for (int i = 0; i < kp; i += 4) {
            v4d o = load4(out + i) + va * load4(g + i);
            memcpy(out + i, &o, sizeof o);
        }
    }
}

/* The Nesterov-Todd scaling at (s, z) (module docstring): d = sqrt(s/z) on the
 * non-negative rows; per block v (v'Jv = 1) and eta with W = eta (2vv' - J);
 * lam = W z.  Returns 0, or -1 when s or z has left the interior. */
INLINE int scaling(const ccg_ipm_problem *p, work_t *W) {
    const double *s = W->s, *z = W->z;
    for (int i = 0; i < p->n_nn; ++i) {
        if (!(s[i] > 0.0 && z[i] > 0.0)) return -1;
        W->d[i] = sqrt(s[i] / z[i]);
        W->lam[i] = sqrt(s[i] * z[i]);
    }
    int o = p->n_nn;
    for (int k = 0; k < p->n_soc; o += p->dim[k], ++k) {
        int d = p->dim[k];
        const double *sk = s + o, *zk = z + o;
        double ss = sk[0] * sk[0] - dot(sk + 1, sk + 1, d - 1);
        double zz = zk[0] * zk[0] - dot(zk + 1, zk + 1, d - 1);
        if (!(sk[0] > 0.0 && zk[0] > 0.0 && ss > 0.0 && zz > 0.0)) return -1;
        double sn = sqrt(ss), zn = sqrt(zz);
        double sz = (sk[0] * zk[0] + dot(sk + 1, zk + 1, d - 1)) / (sn * zn);
        double gamma = sqrt(0.5 * (1.0 + sz));
        double *v = W->v + o;
        v[0] = (sk[0] / sn + zk[0] / zn) / (2.0 * gamma);
        for (int i = 1; i < d; ++i) v[i] = (sk[i] / sn - zk[i] / zn) / (2.0 * gamma);
        double nv = sqrt(2.0 * (v[0] + 1.0));
        v[0] = (v[0] + 1.0) / nv;
        for (int i = 1; i < d; ++i) v[i] /= nv;
        W->eta[k] = sqrt(sn / zn);
        double t = dot(v, zk, d);
        double *l = W->lam + o;
        l[0] = W->eta[k] * (2.0 * v[0] * t - zk[0]);
        for (int i = 1; i < d; ++i) l[i] = W->eta[k] * (2.0 * v[i] * t + zk[i]);
    }
    return 0;
}

/* out = W^{-1} x (inverse = 0: out = W x); W^{-1} = (2 Jvv'J - J) / eta per block. */
INLINE void scale(const ccg_ipm_problem *p, const work_t *W, const double *x, double *out,
                  int inverse) {
    for (int i = 0; i < p->n_nn; ++i) out[i] = inverse ? x[i] / W->d[i] : x[i] * W->d[i];
    int o = p->n_nn;
    for (int k = 0; k < p->n_soc; o += p->dim[k], ++k) {
        int d = p->dim[k];
        const double *v = W->v + o, *xk = x + o;
        double *ok = out + o;
        if (inverse) {
            double t = v[0] * xk[0] - dot(v + 1, xk + 1, d - 1), e = 1.0 / W->eta[k];
            ok[0] = e * (2.0 * v[0] * t - xk[0]);
            for (int i = 1; i < d; ++i) ok[i] = e * (-2.0 * v[i] * t + xk[i]);
        } else {
            double t = dot(v, xk, d), e = W->eta[k];
            ok[0] = e * (2.0 * v[0] * t - xk[0]);
            for (int i = 1; i < d; ++i) ok[i] = e * (2.0 * v[i] * t + xk[i]);
        }
    }
}

/* out = u o v (the Jordan product: u_i v_i, and per block (u'v, u0 v1 + v0 u1)). */
INLINE void arrow(const ccg_ipm_problem *p, const double *u, const double *v, double *out) {
    for (int i = 0; i < p->n_nn; ++i) out[i] = u[i] * v[i];
    int o = p->n_nn;
    for (int k = 0; k < p->n_soc; o += p->dim[k], ++k) {
        int d = p->dim[k];
        const double *uk = u + o, *vk = v + o;
        double *ok = out + o;
        double head = dot(uk, vk, d);
        for (int i = 1; i < d; ++i) ok[i] = uk[0] * vk[i] + vk[0] * uk[i];
        ok[0] = head;
    }
}

/* out = lam \ r, the x with lam o x = r. */
INLINE void arrow_solve(const ccg_ipm_problem *p, const double *lam, const double *r,
                        double *out) {
    for (int i = 0; i < p->n_nn; ++i) out[i] = r[i] / lam[i];
    int o = p->n_nn;
    for (int k = 0; k < p->n_soc; o += p->dim[k], ++k) {
        int d = p->dim[k];
        const double *l = lam + o, *rk = r + o;
        double *ok = out + o;
        double x0 = (l[0] * rk[0] - dot(l + 1, rk + 1, d - 1)) /
                    (l[0] * l[0] - dot(l + 1, l + 1, d - 1));
        ok[0] = x0;
        for (int i = 1; i < d; ++i) ok[i] = (rk[i] - x0 * l[i]) / l[0];
    }
}

/* The largest a with u + a d in K, for u in int K (HUGE_VAL when unbounded): per block
 * the smallest positive root of (u0 + a d0)^2 - |u1 + a d1|^2, c / (-b + sqrt(b^2 - ac)). */
INLINE double max_step(const ccg_ipm_problem *p, const double *u, const double *dd) {
    double a = HUGE_VAL;
    for (int i = 0; i < p->n_nn; ++i)
        if (dd[i] < 0.0 && -u[i] / dd[i] < a) a = -u[i] / dd[i];
    int o = p->n_nn;
    for (int k = 0; k < p->n_soc; o += p->dim[k], ++k) {
        int d = p->dim[k];
        const double *uk = u + o, *dk = dd + o;
        double qa = dk[0] * dk[0] - dot(dk + 1, dk + 1, d - 1);
        double qb = uk[0] * dk[0] - dot(uk + 1, dk + 1, d - 1);
        double qc = uk[0] * uk[0] - dot(uk + 1, uk + 1, d - 1);
        double disc = qb * qb - qa * qc;
        if (disc >= 0.0 && (qa < 0.0 || qb < 0.0)) {
            double r = qc / (-qb + sqrt(disc));
            if (r < a) a = r;
        }
    }
    return a;
}

/* In-place lower Cholesky factor of the n x n row-major M; -1 unless positive definite. */
INLINE int cholesky(double *M, int n) {
    for (int j = 0; j < n; ++j) {
        double *rj = M + (size_t)j * n;
        double djj = rj[j] - dot(rj, rj, j);
        if (!(djj > 0.0)) return -1;
        double ljj = sqrt(djj), inv = 1.0 / ljj;
        rj[j] = ljj;
        for (int i = j + 1; i < n; ++i) {
            double *ri = M + (size_t)i * n;
            ri[j] = (ri[j] - dot(ri, rj, j)) * inv;
        }
    }
    return 0;
}

/* x = (L L')^{-1} x for the lower factor L (row-major). */
INLINE void chol_solve(const double *L, int n, double *x) {
    for (int i = 0; i < n; ++i) x[i] = (x[i] - dot(L + (size_t)i * n, x, i)) / L[(size_t)i * n + i];
    for (int i = n - 1; i >= 0; --i) {
        double t = x[i];
        for (int j = i + 1; j < n; ++j) t -= L[(size_t)j * n + i] * x[j];
        x[i] = t / L[(size_t)i * n + i];
    }
}

/* M = H + Ght Ght' + reg I (lower triangle) for Ght = the columns of W^{-1}G as rows:
 * 4 x 2 blocks of dot products over the padded rows, eight vector accumulators. */
INLINE void normal_matrix(const ccg_ipm_problem *p, work_t *W) {
    int nw = p->n_w, kp = pad4(p->n_k), nwp = pad4(p->n_w);
    const double *R = W->Ght;
    for (int a = 0; a < nwp; a += 4) {
        const double *A0 = R + (size_t)a * kp, *A1 = A0 + kp, *A2 = A1 + kp, *A3 = A2 + kp;
        for (int b = 0; b <= a + 2; b += 2) {
            const double *B0 = R + (size_t)b * kp, *B1 = B0 + kp;
            v4d z = {0.0, 0.0, 0.0, 0.0};
            v4d s00 = z, s01 = z, s10 = z, s11 = z, s20 = z, s21 = z, s30 = z, s31 = z;
            for (int k = 0; k < kp; k += 4) {
                v4d b0 = load4(B0 + k), b1 = load4(B1 + k), x = load4(A0 + k);
                s00 += x * b0;
                s01 += x * b1;
                x = load4(A1 + k);
                s10 += x * b0;
                s11 += x * b1;
                x = load4(A2 + k);
                s20 += x * b0;
                s21 += x * b1;
                x = load4(A3 + k);
                s30 += x * b0;
                s31 += x * b1;
            }
            v4d sums[4][2] = {{s00, s01}, {s10, s11}, {s20, s21}, {s30, s31}};
            for (int i = 0; i < 4; ++i)
                for (int j = 0; j < 2; ++j) {
                    int r = a + i, c = b + j;
                    if (r < nw && c <= r)
                        W->M[(size_t)r * nw + c] = p->H[(size_t)r * nw + c] + hsum(sums[i][j]);
                }
        }
    }
    for (int a = 0; a < nw; ++a) W->M[(size_t)a * nw + a] += p->reg;
}

/* One Newton direction for the complementarity right-hand side rc (module docstring):
 * lrc = lam \ rc, (H + G'W^{-2}G) dw = -rd - Ght (W^{-1} rp + lrc),
 * dz = Ght' dw + W^{-1} rp + lrc (scaled), ds = lrc - dz (scaled). */
INLINE void newton(const ccg_ipm_problem *p, work_t *W, const double *rc, double *ds,
                   double *dz) {
    int nw = p->n_w, nk = p->n_k, kp = pad4(p->n_k);
    arrow_solve(p, W->lam, rc, W->lrc);
    for (int i = 0; i < nk; ++i) W->tmp_k[i] = W->wrp[i] + W->lrc[i];
    for (int a = 0; a < nw; ++a)
        W->dw[a] = -W->rd[a] - dot4(W->Ght + (size_t)a * kp, W->tmp_k, kp);
    chol_solve(W->M, nw, W->dw);
    rows_t_v(W->Ght, nw, kp, W->dw, dz);
    for (int i = 0; i < nk; ++i) {
        dz[i] += W->tmp_k[i];
        ds[i] = W->lrc[i] - dz[i];
    }
}

/* v += (1 + t) e unless v is inside K by a margin, t = its largest violation. */
INLINE void shift_into_cone(const ccg_ipm_problem *p, double *v) {
    double t = -HUGE_VAL;
    for (int i = 0; i < p->n_nn; ++i) t = fmax(t, -v[i]);
    int o = p->n_nn;
    for (int k = 0; k < p->n_soc; o += p->dim[k], ++k)
        t = fmax(t, sqrt(dot(v + o + 1, v + o + 1, p->dim[k] - 1)) - v[o]);
    if (t < -1e-8) return;
    for (int i = 0; i < p->n_nn; ++i) v[i] += 1.0 + t;
    o = p->n_nn;
    for (int k = 0; k < p->n_soc; o += p->dim[k], ++k) v[o] += 1.0 + t;
}

/* CVXOPT's start: (H + G'G) w = -c + G'h, s = h - G w, z = -s, each shifted into K. */
INLINE void start(const ccg_ipm_problem *p, work_t *W) {
    int nw = p->n_w, nk = p->n_k, kp = pad4(p->n_k);
    for (int a = 0; a < nw; ++a) W->w[a] = -W->c[a] + dot4(p->Gt + (size_t)a * kp, W->h, kp);
    chol_solve(p->L0, nw, W->w);
    rows_t_v(p->Gt, nw, kp, W->w, W->s);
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
                     double *info) {
    int nw = p->n_w, nk = p->n_k, kp = pad4(p->n_k);
    gemv(p->H, nw, nw, nw, W->w, NULL, W->Hw);
    for (int a = 0; a < nw; ++a) W->rd[a] = W->Hw[a] + W->c[a] + dot4(p->Gt + (size_t)a * kp, W->z, kp);
    rows_t_v(p->Gt, nw, kp, W->w, W->rp);
    for (int i = 0; i < nk; ++i) W->rp[i] += W->s[i] - W->h[i];
    double gap = dot(W->s, W->z, nk);
    double pobj = 0.5 * dot(W->w, W->Hw, nw) + dot(W->c, W->w, nw);
    info[1] = max_abs(W->rp, nk) / hn;
    info[2] = max_abs(W->rd, nw) / cn;
    info[3] = gap;
    if (info[1] <= t && info[2] <= t && (gap <= t || gap <= t * fabs(pobj))) return 1;
    double hz = dot(W->h, W->z, nk), gz = 0.0;
    for (int a = 0; a < nw; ++a) gz = fmax(gz, fabs(W->rd[a] - W->Hw[a] - W->c[a]));
    return hz < 0.0 && gz <= p->farkas * -hz ? -1 : 0;
}

/* The iteration (module docstring) to tolerance t, from the start or (resume) from the
 * iterate left in W; returns the status and leaves the iterate in W. */
HOT static int iterate(const ccg_ipm_problem *p, work_t *W, double t, int resume,
                       double *info) {
    int nw = p->n_w, nk = p->n_k, kp = pad4(p->n_k), nu = p->n_nn + p->n_soc;
    double hn = fmax(1.0, max_abs(W->h, nk)), cn = fmax(1.0, max_abs(W->c, nw));
    if (!resume) start(p, W);
    for (int it = 0;; ++it) {
        info[0] = it;
        int verdict = residuals(p, W, hn, cn, t, info);
        if (verdict) return verdict > 0 ? IPM_SOLVED : IPM_FARKAS;
        if (it == p->max_iter) return IPM_MAX_ITER;
        if (!(max_abs(W->w, nw) <= p->diverged)) return IPM_DIVERGED;
        if (scaling(p, W) < 0) return IPM_NUMERICAL;
        for (int a = 0; a < nw; ++a)
            scale(p, W, p->Gt + (size_t)a * kp, W->Ght + (size_t)a * kp, 1);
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
        for (int i = 0; i < p->n_nn; ++i) W->rc[i] += sigma * mu;
        for (int k = 0, o = p->n_nn; k < p->n_soc; o += p->dim[k], ++k) W->rc[o] += sigma * mu;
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
