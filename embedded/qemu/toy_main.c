/* Toy bare-metal test: run the single-precision CasADi functions of
 * embedded/gen_toy.py against host (double CasADi) reference values, then
 * measure instructions per call under `qemu -icount shift=0`.
 * Prints "N passed, M failed" and returns non-zero on any failure. */
#include <math.h>
#include <stdint.h>
#include "semihost.h"
#include "icount.h"
#include "toy_ref.h"

#define REPS      10   /* correctness repetitions over all reference points */
#define TIME_REPS 20   /* timing repetitions over all reference points */
#define MAX_ARG   16
#define MAX_IW    64
#define MAX_W     512
#define MAX_OUT   64

static const casadi_real *arg[MAX_ARG];
static casadi_real *res[MAX_ARG];
static casadi_int iw[MAX_IW];
static casadi_real w[MAX_W];
static casadi_real out[8][MAX_OUT];

static int noop_fn(const casadi_real **a, casadi_real **r, casadi_int *i, casadi_real *ww, int mem)
{
    (void)a; (void)r; (void)i; (void)ww; (void)mem;
    return 0;
}

/* read through a volatile pointer: the call can neither be inlined nor hoisted */
static casadi_fn volatile call_ptr;

static void set_args(const struct ref_case *c, int r)
{
    int k;
    for (k = 0; k < c->n_in; k++)
        arg[k] = c->in[k] + r * c->nin[k];
}

static float fabs_f(float x) { return x < 0.0f ? -x : x; }

static uint32_t time_loop(const struct ref_case *c, casadi_fn fn)
{
    uint32_t t0, t1;
    int rep, r;
    call_ptr = fn;
    t0 = icount_now();
    for (rep = 0; rep < TIME_REPS; rep++)
        for (r = 0; r < c->n_ref; r++) {
            set_args(c, r);
            (void)call_ptr(arg, res, iw, w, 0);
        }
    t1 = icount_now();
    return icount_ticks(t0, t1);
}

/* libm reference point for the plausibility check: sinf/cosf over [-3, 3] */
#define N_TRIG 64
static volatile float trig_sink;
static float trig_x[N_TRIG];
static float (*volatile trig_ptr)(float);
static float ident_f(float x) { return x; }

static uint32_t time_trig(float (*fn)(float))
{
    uint32_t t0, t1;
    int rep, i;
    trig_ptr = fn;
    t0 = icount_now();
    for (rep = 0; rep < TIME_REPS; rep++)
        for (i = 0; i < N_TRIG; i++)
            trig_sink = trig_ptr(trig_x[i]);
    t1 = icount_now();
    return icount_ticks(t0, t1);
}

static void report_trig(const char *name, float (*fn)(float), float ipt)
{
    uint32_t t_fn = time_trig(fn), t_id = time_trig(ident_f);
    sh_puts("INSTR libm "); sh_puts(name); sh_puts(": ");
    sh_put_fixed((float)(t_fn - t_id) * ipt / (float)(TIME_REPS * N_TRIG), 1);
    sh_puts(" instructions/call, x in [-3, 3]\n");
}

int main(void)
{
    long passed = 0, failed = 0;
    int ci, k, r, rep, i, reported = 0, implausible = 0;
    float ipt;

    sh_puts("toy CasADi float test on mps2-an386 (Cortex-M4F)\n");
    for (ci = 0; ci < N_REF_CASES; ci++) {
        const struct ref_case *c = &ref_cases[ci];
        float max_err = 0.0f;
        if (c->sz_arg > MAX_ARG || c->sz_res > MAX_ARG || c->sz_iw > MAX_IW ||
            c->sz_w > MAX_W || c->n_out > 8) {
            sh_puts(c->name); sh_puts(": work arrays too small\n");
            failed++;
            continue;
        }
        for (k = 0; k < c->n_out; k++) {
            if (c->nout[k] > MAX_OUT) { sh_puts("output too large\n"); return 2; }
            res[k] = out[k];
        }
        for (rep = 0; rep < REPS; rep++) {
            for (r = 0; r < c->n_ref; r++) {
                int ok = 1;
                set_args(c, r);
                if (c->fn(arg, res, iw, w, 0) != 0)
                    ok = 0;
                for (k = 0; k < c->n_out; k++) {
                    for (i = 0; i < c->nout[k]; i++) {
                        float want = c->out[k][r * c->nout[k] + i];
                        float got = out[k][i];
                        float err = fabs_f(got - want);
                        float tol = REF_RTOL * fabs_f(want) + REF_ATOL;
                        float rel = err / (fabs_f(want) + 1.0f);
                        if (rel > max_err) max_err = rel;
                        if (!(err <= tol)) {   /* also catches NaN */
                            ok = 0;
                            if (reported++ < 10) {
                                sh_puts("  MISMATCH "); sh_puts(c->name);
                                sh_puts(" point "); sh_put_int(r);
                                sh_puts(" out"); sh_put_int(k); sh_putc('['); sh_put_int(i);
                                sh_puts("]: got "); sh_put_float(got, 8);
                                sh_puts(" want "); sh_put_float(want, 8); sh_putc('\n');
                            }
                        }
                    }
                }
                if (ok) passed++; else failed++;
            }
        }
        sh_puts(c->name); sh_puts(": "); sh_put_int((long)c->n_ref * REPS);
        sh_puts(" calls checked, max |err|/(1+|ref|) = "); sh_put_float(max_err, 3);
        sh_putc('\n');
    }

    icount_init();
    ipt = icount_calibrate();
    sh_puts("icount: "); sh_put_fixed(ipt, 3);
    sh_puts(" instructions per SysTick tick (calibrated; 40 expected with -icount shift=0)\n");
    for (i = 0; i < N_TRIG; i++)
        trig_x[i] = -3.0f + 6.0f * (float)i / (float)(N_TRIG - 1);
    report_trig("sinf", sinf, ipt);
    report_trig("cosf", cosf, ipt);
    for (ci = 0; ci < N_REF_CASES; ci++) {
        const struct ref_case *c = &ref_cases[ci];
        float calls = (float)(TIME_REPS * c->n_ref);
        uint32_t t_fn = time_loop(c, c->fn);
        uint32_t t_noop = time_loop(c, noop_fn);
        float per_call = (float)(t_fn - t_noop) * ipt / calls;
        float overhead = (float)t_noop * ipt / calls;
        sh_puts("INSTR "); sh_puts(c->name); sh_puts(": ");
        sh_put_fixed(per_call, 1);
        sh_puts(" instructions/call (net of a no-op call; loop+call overhead ");
        sh_put_fixed(overhead, 1); sh_puts("); graph: ");
        sh_put_int(c->n_arith); sh_puts(" arith ops + "); sh_put_int(c->n_libm);
        sh_puts(" libm calls\n");
        /* sanity: >= 1 instruction per arithmetic op; <= 10 per op + 250 per libm call */
        if (ipt > 1.0f &&
            (per_call < (float)c->n_arith || per_call > 10.0f * (float)c->n_arith + 250.0f * (float)c->n_libm)) {
            sh_puts("  IMPLAUSIBLE instruction count\n");
            implausible++;
        }
    }

    sh_put_int(passed); sh_puts(" passed, "); sh_put_int(failed); sh_puts(" failed\n");
    if (failed) return 1;
    if (implausible) return 2;
    return 0;
}
