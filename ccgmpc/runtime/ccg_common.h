/*
 * What both compiled extensions (polish.c, ipm.c) use.  Plain C99: the compiler-specific
 * parts below are optional and each has a portable fallback.
 *
 * HOT, the attribute of their hot functions: GCC on x86-64 Linux compiles such a
 * function twice and picks one at load time from the CPU's features: x86-64-v3
 * (AVX2 + FMA; GCC >= 12) or AVX2 (older GCC), and the baseline.  Elsewhere the
 * attribute is empty and the baseline is all there is.
 *
 * CCG_DECLARE and CCG_OFFSET_SIZE expand a struct's field list, written once as an X-macro
 * X(type, name), into the struct and into its layout report: the Python mirror (ctypes)
 * of the struct is compared against that report at load.
 */
#ifndef CCG_COMMON_H
#define CCG_COMMON_H

#include <math.h>
#include <stddef.h>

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
