/* Fixed-step closed loop on the host: repeatedly calls a CasADi-generated step
 * function STEP(Z[nz]) -> Z_next[nz] (Z = [t, X], one RK4 step of the closed loop),
 * n_steps times, timing the whole loop inside C.  Build, e.g.:
 *   gcc -O2 -DSTEP=cl_rk4_step loop.c cl_rk4_step.c -lm
 * Usage: loop Z0_FILE N_STEPS N_REPEATS
 * Prints "loop_ms <x>" per repeat and then "final <Z_final...>" of the last repeat. */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#ifndef STEP
#error "compile with -DSTEP=<casadi function name>"
#endif
#ifndef casadi_real
#define casadi_real double
#endif
#ifndef casadi_int
#define casadi_int int
#endif
#define CAT_(a, b) a##b
#define CAT(a, b) CAT_(a, b)
#define S_(s) CAT(STEP, s)

int STEP(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem);
int S_(_work)(casadi_int* sz_arg, casadi_int* sz_res, casadi_int* sz_iw, casadi_int* sz_w);
const casadi_int* S_(_sparsity_in)(casadi_int i);

static double now_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return 1e9 * (double)ts.tv_sec + (double)ts.tv_nsec;
}

int main(int argc, char** argv) {
    if (argc < 4) { fprintf(stderr, "usage: %s Z0 N_STEPS N_REPEATS\n", argv[0]); return 2; }
    long n_steps = atol(argv[2]), n_rep = atol(argv[3]);
    casadi_int sz_arg, sz_res, sz_iw, sz_w;
    S_(_work)(&sz_arg, &sz_res, &sz_iw, &sz_w);
    const casadi_int* sp = S_(_sparsity_in)(0);
    casadi_int nz = sp[2] == 1 ? sp[0] * sp[1] : sp[2 + sp[1]]; /* [nrow, ncol, 1] = dense */
    casadi_real *z0 = calloc((size_t)nz, sizeof *z0), *a = calloc((size_t)nz, sizeof *a),
                *b = calloc((size_t)nz, sizeof *b);
    FILE* fh = fopen(argv[1], "r");
    if (!fh) { perror(argv[1]); return 2; }
    for (casadi_int k = 0; k < nz; ++k) if (fscanf(fh, "%lf", &z0[k]) != 1) return 2;
    fclose(fh);
    const casadi_real** arg = calloc((size_t)sz_arg + 1, sizeof *arg);
    casadi_real** res = calloc((size_t)sz_res + 1, sizeof *res);
    casadi_int* iw = calloc((size_t)sz_iw + 1, sizeof *iw);
    casadi_real* w = calloc((size_t)sz_w + 1, sizeof *w);
    for (long r = 0; r < n_rep; ++r) {
        memcpy(a, z0, (size_t)nz * sizeof *a);
        double t0 = now_ns();
        for (long k = 0; k < n_steps; ++k) {
            arg[0] = a; res[0] = b;
            STEP(arg, res, iw, w, 0);
            casadi_real* tmp = a; a = b; b = tmp;
        }
        double t1 = now_ns();
        printf("loop_ms %.6f\n", (t1 - t0) * 1e-6);
    }
    printf("final");
    for (casadi_int k = 0; k < nz; ++k) printf(" %.17g", a[k]);
    printf("\n");
    return 0;
}
