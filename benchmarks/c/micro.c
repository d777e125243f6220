/* Micro-benchmark of one CasADi-generated C function (standard CasADi calling
 * convention).  Build, e.g.:
 *   gcc -O2 -DFN=wip_plant -Igenerated/c benchmarks/c/micro.c generated/c/wip_plant.c -lm
 * Usage: micro INPUTS_FILE N_CALLS N_REPEATS
 *   INPUTS_FILE: whitespace-separated numbers, the nonzeros of every input in order
 *   (missing values are filled with 0).  Prints one line per repeat: "ns_per_call <x>",
 *   then "out0 <first output value>" (a sink, so the calls cannot be elided). */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#ifndef FN
#error "compile with -DFN=<casadi function name>"
#endif
#ifndef casadi_real
#define casadi_real double
#endif
#ifndef casadi_int
#define casadi_int int
#endif
#define CAT_(a, b) a##b
#define CAT(a, b) CAT_(a, b)
#define F_(s) CAT(FN, s)

int FN(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem);
int F_(_work)(casadi_int* sz_arg, casadi_int* sz_res, casadi_int* sz_iw, casadi_int* sz_w);
casadi_int F_(_n_in)(void);
casadi_int F_(_n_out)(void);
const casadi_int* F_(_sparsity_in)(casadi_int i);
const casadi_int* F_(_sparsity_out)(casadi_int i);

/* CasADi compressed sparsity: [nrow, ncol, 1] means dense, else [nrow, ncol, colind..., row...] */
static casadi_int nnz(const casadi_int* sp) { return sp[2] == 1 ? sp[0] * sp[1] : sp[2 + sp[1]]; }

static double now_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return 1e9 * (double)ts.tv_sec + (double)ts.tv_nsec;
}

int main(int argc, char** argv) {
    if (argc < 4) { fprintf(stderr, "usage: %s INPUTS N_CALLS N_REPEATS\n", argv[0]); return 2; }
    long n_calls = atol(argv[2]), n_rep = atol(argv[3]);
    casadi_int sz_arg, sz_res, sz_iw, sz_w;
    F_(_work)(&sz_arg, &sz_res, &sz_iw, &sz_w);
    casadi_int n_in = F_(_n_in)(), n_out = F_(_n_out)();
    const casadi_real** arg = calloc((size_t)(sz_arg > n_in ? sz_arg : n_in), sizeof *arg);
    casadi_real** res = calloc((size_t)(sz_res > n_out ? sz_res : n_out), sizeof *res);
    casadi_int* iw = calloc((size_t)sz_iw + 1, sizeof *iw);
    casadi_real* w = calloc((size_t)sz_w + 1, sizeof *w);
    FILE* fh = fopen(argv[1], "r");
    if (!fh) { perror(argv[1]); return 2; }
    for (casadi_int i = 0; i < n_in; ++i) {
        casadi_int n = nnz(F_(_sparsity_in)(i));
        casadi_real* v = calloc((size_t)n + 1, sizeof *v);
        for (casadi_int k = 0; k < n; ++k) if (fscanf(fh, "%lf", &v[k]) != 1) v[k] = 0.0;
        arg[i] = v;
    }
    fclose(fh);
    for (casadi_int i = 0; i < n_out; ++i)
        res[i] = calloc((size_t)nnz(F_(_sparsity_out)(i)) + 1, sizeof(casadi_real));
    volatile double sink = 0.0;
    for (long k = 0; k < n_calls / 10 + 1; ++k) { FN(arg, res, iw, w, 0); sink += res[0][0]; } /* warm-up */
    for (long r = 0; r < n_rep; ++r) {
        double t0 = now_ns();
        for (long k = 0; k < n_calls; ++k) { FN(arg, res, iw, w, 0); sink += res[0][0]; }
        double t1 = now_ns();
        printf("ns_per_call %.3f\n", (t1 - t0) / (double)n_calls);
    }
    printf("out0 %.17g\n", res[0][0]);
    return sink != sink; /* NaN -> 1 */
}
