/* ccgx: the entry points of the two solver units (ccgx_ipm.c, ccgx_polish.c) that the
 * runtime (ccgx.c) calls, problem by problem (i = 0 .. CCGX_PROBLEMS - 1).  Generated. */
#ifndef CCGX_SOLVERS_H
#define CCGX_SOLVERS_H

#include <stddef.h>

size_t ccgx_ipm_dwork_of(int i);
int ccgx_ipm_run(int i, double *work, const double *b, double *z, double *y, double *info,
                 double tol, int resume);
size_t ccgx_polish_dwork_of(int i);
size_t ccgx_polish_iwork_of(int i);
int ccgx_polish_run(int i, double *dwork, int *iwork, const double *z0, const double *y0,
                    const double *b, double *z, double *y, double *report);

#endif
