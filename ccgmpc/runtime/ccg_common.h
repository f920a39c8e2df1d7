/*
 * What both compiled extensions (polish.c, ipm.c) use.
 *
 * HOT, the attribute of their hot functions: GCC on x86-64 Linux compiles such a
 * function twice and picks one at load time from the CPU's features: x86-64-v3
 * (AVX2 + FMA; GCC >= 12) or AVX2 (older GCC), and the baseline.  Elsewhere the
 * attribute is empty and the baseline is all there is.
 */
#ifndef CCG_COMMON_H
#define CCG_COMMON_H

#include <math.h>

#if defined(__GNUC__) && defined(__x86_64__) && defined(__linux__) && !defined(__clang__)
#if __GNUC__ >= 12
#define HOT __attribute__((target_clones("arch=x86-64-v3", "default")))
#else
#define HOT __attribute__((target_clones("avx2", "default")))
#endif
#else
#define HOT
#endif

/* max |v_i|, NaN when any v_i is NaN. */
static inline double max_abs(const double *v, int n) {
    double m = 0.0;
    for (int i = 0; i < n; ++i) {
        double a = fabs(v[i]);
        if (!(a <= m)) m = a;
    }
    return m;
}

#endif
