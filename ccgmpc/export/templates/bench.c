/*
 * ccgx bench: reads states as example does, steps each one `repeat` times (argv[1],
 * default 5) and prints per state the fastest tick in nanoseconds (POSIX clock_gettime,
 * CLOCK_MONOTONIC).  A tool beside the library, not part of it.  Generated.
 */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "ccgx.h"
#include "ccgx_state_line.h"

static ccgx_workspace ws;

static double now(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec * 1e9 + (double)t.tv_nsec;
}

int main(int argc, char **argv) {
    int repeat = argc > 1 ? atoi(argv[1]) : 5;
    if (ccgx_init(&ws) != 0) return 2;
    char line[4096];
    while (fgets(line, sizeof line, stdin)) {
        long k;
        double x[CCGX_NX];
        int got = ccgx_read_state(line, &k, x);
        if (got == 0) continue;
        if (got < 0) {
            fprintf(stderr, "error: a line needs k and %d numbers\n", CCGX_NX);
            return 2;
        }
        double best = -1.0;
        ccgx_result r;
        for (int j = 0; j < (repeat > 0 ? repeat : 1); ++j) {
            double t0 = now();
            ccgx_step(&ws, x, (int)k, &r);
            double t = now() - t0;
            if (best < 0.0 || t < best) best = t;
        }
        printf("%.0f %d %d\n", best, r.mode, r.index);
    }
    return 0;
}
