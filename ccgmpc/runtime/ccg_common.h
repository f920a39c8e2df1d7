/*
 * What both compiled extensions (polish.c, ipm.c) use.  Plain C99: the compiler-specific
 * parts below are optional and each has a portable fallback.
 *
 * HOT, the attribute of their hot functions: GCC on x86-64 Linux compiles such a
 * function twice and picks one at load time from the CPU's features: x86-64-v3
 * (AVX2 + FMA; GCC >= 12) or AVX2 (older GCC), and the baseline.  Elsewhere the
 * attribute is empty and the baseline is all there is.
 *
 * v4d: four doubles in one vector (the GCC/Clang vector extension) or, without it or with
 * CCG_NO_VECTOR defined, in a struct with the same operations lane by lane; the hot
 * kernels of both files are written with it.
 *
 * CCG_DECLARE and CCG_OFFSET_SIZE expand a struct's field list, written once as an X-macro
 * X(type, name), into the struct and into its layout report: the Python mirror (ctypes)
 * of the struct is compared against that report at load.
 */
#ifndef CCG_COMMON_H
#define CCG_COMMON_H

#include <math.h>
#include <stddef.h>
#include <string.h>

#if defined(__GNUC__) && defined(__x86_64__) && defined(__linux__) && !defined(__clang__)
#if __GNUC__ >= 12
#define HOT __attribute__((target_clones("arch=x86-64-v3", "default")))
#else
#define HOT __attribute__((target_clones("avx2", "default")))
#endif
#else
#define HOT
#endif

#if defined(__GNUC__)
#define INLINE static inline __attribute__((always_inline))
#else
#define INLINE static inline
#endif

#if defined(__clang__)
#pragma clang diagnostic ignored "-Wpsabi" /* v4d never crosses a call: all users inline */
#elif defined(__GNUC__)
#pragma GCC diagnostic ignored "-Wpsabi"
#endif

#if (defined(__GNUC__) || defined(__clang__)) && !defined(CCG_NO_VECTOR)
/* Four doubles in one vector (the GCC/Clang extension); the operations are macros, so
 * that no vector is passed by value. */
typedef double v4d __attribute__((vector_size(32)));
#define splat(x) ((v4d){(x), (x), (x), (x)})
#define madd(acc, a, b) ((acc) + (a) * (b))
#define add4(a, b) ((a) + (b))
#define hsum(v) (((v)[0] + (v)[1]) + ((v)[2] + (v)[3]))
#define mul4(a, b) ((a) * (b))
#else
/* Four doubles in a struct, for a compiler without the vector extension (or with
 * CCG_NO_VECTOR defined): the same kernels, lane by lane. */
typedef struct {
    double x[4];
} v4d;

INLINE v4d splat(double x) {
    v4d v = {{x, x, x, x}};
    return v;
}
INLINE v4d madd(v4d acc, v4d a, v4d b) {
    for (int i = 0; i < 4; ++i) acc.x[i] += a.x[i] * b.x[i];
    return acc;
}
INLINE v4d add4(v4d a, v4d b) {
    for (int i = 0; i < 4; ++i) a.x[i] += b.x[i];
    return a;
}
INLINE double hsum(v4d v) { return (v.x[0] + v.x[1]) + (v.x[2] + v.x[3]); }
INLINE v4d mul4(v4d a, v4d b) {
    for (int i = 0; i < 4; ++i) a.x[i] *= b.x[i];
    return a;
}
#endif

/* Loads through memcpy, so no alignment is assumed. */
INLINE v4d load4(const double *x) {
    v4d v;
    memcpy(&v, x, sizeof v);
    return v;
}

/* Stores through memcpy, so no alignment is assumed (a macro: no vector passed by value). */
#define store4(x, v)                               \
    do {                                           \
        v4d store4_v = (v);                        \
        memcpy((x), &store4_v, sizeof store4_v);   \
    } while (0)

/* s[q] = the four-lane FMA sums of r_q · x over [0, m4), m4 a multiple of 4, for four rows
 * sharing the loads of x: the tile kernel of the Cholesky factorisations of ipm.c and
 * polish.c, which reduce the lanes and add the tail each their own way. */
INLINE void madd4_rows(const double *x, const double *r0, const double *r1, const double *r2,
                       const double *r3, int m4, v4d s[4]) {
    s[0] = splat(0.0);
    s[1] = s[0];
    s[2] = s[0];
    s[3] = s[0];
    for (int k = 0; k < m4; k += 4) {
        v4d xk = load4(x + k);
        s[0] = madd(s[0], load4(r0 + k), xk);
        s[1] = madd(s[1], load4(r1 + k), xk);
        s[2] = madd(s[2], load4(r2 + k), xk);
        s[3] = madd(s[3], load4(r3 + k), xk);
    }
}

/* A struct field of an X-macro field list. */
#define CCG_DECLARE(type, name) type name;
/* Its offset and size, for the layout report (CCG_STRUCT names the struct). */
#define CCG_OFFSET_SIZE(type, name) offsetof(CCG_STRUCT, name), sizeof(((CCG_STRUCT *)0)->name),

/* Copies the layout report {sizeof, then (offset, size) per field} into out (at most cap
 * entries) and returns its length. */
static inline size_t ccg_layout(const size_t *report, size_t n, size_t *out, size_t cap) {
    for (size_t i = 0; i < n && i < cap; ++i) out[i] = report[i];
    return n;
}

/* max |v_i|, NaN when any v_i is NaN. */
static inline double max_abs(const double *v, int n) {
    double m = 0.0;
    for (int i = 0; i < n; ++i) {
        double a = fabs(v[i]);
        if (!(a <= m)) m = a;
    }
    return m;
}

/* v_0 - |v_{1:d}|, the distance of v from the boundary of the second-order cone Q^d
 * (>= 0 iff v in Q^d), for a block of d >= 1 rows. */
static inline double soc_gap(const double *v, int d) {
    double t = 0.0;
    for (int i = 1; i < d; ++i) t += v[i] * v[i];
    return v[0] - sqrt(t);
}

#endif
