/* Description of one CasADi function under test (filled in by the generated toy_ref.h). */
#ifndef REF_CASE_H
#define REF_CASE_H

#ifndef casadi_real
#define casadi_real float
#endif
#ifndef casadi_int
#define casadi_int int
#endif

typedef int (*casadi_fn)(const casadi_real **arg, casadi_real **res, casadi_int *iw,
                         casadi_real *w, int mem);

struct ref_case {
    const char *name;
    casadi_fn fn;
    int n_in, n_out;
    const int *nin, *nout;               /* nonzeros per input / output */
    const float *const *in, *const *out; /* [k][r * n + i], r = 0..n_ref-1 */
    int n_ref;
    int sz_arg, sz_res, sz_iw, sz_w;
    int n_arith, n_libm;                 /* op counts of the expression graph */
};

#endif
