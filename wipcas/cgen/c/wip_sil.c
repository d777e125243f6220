/* wip_sil.c: software-in-the-loop driver of the firmware (issue 17).  Hand-written
 * (wipcas/cgen/c/); NOT part of the firmware: wipcas compiles it with the output of
 * `wipcas codegen` (wip_firmware.c, wip_controller_step[_f32].c, wip_reference[_f32].c,
 * wip_plant_step.c) and wip_sil_plant.c into one shared library that wipcas.sim.sampled calls through ctypes.
 *
 * The sampled-data loop of docs/core.md, at t_k = k*dt, k = 0..n:
 *   push:  if k == kick_k: x[6] += kick                       (theta_dot jumps, rad/s)
 *   ref  = wip_reference[_f32](t_k)                           (firmware precision)
 *   y    = (wip_real)(x + noise[min(k / noise_per, n_noise - 1)])  (noise may be NULL)
 *   st   = wip_step(&ctx, y, ref, tau)                        (tau = 0 unless WIP_OK)
 *   k == n: stop (completed); a stopping status: stop (firmware fault)
 *   every SIL_CLOCK_EVERY samples: wall time since the call > max_wall_s: stop (budget)
 *   x    = wip_plant_step(x, (double)tau, p, dt)              (double RK4, ZOH)
 *   x not finite or |x_i| > div_limit: stop (diverged); |theta| >= fall_limit: stop (fell)
 * Python's twin of this loop is wipcas.sim.sampled.run_python: same order, same numbers.
 *
 * One controller per library instance: the firmware keeps its CasADi work arrays in
 * file-scope statics and this driver keeps the context in one, so wipcas loads one copy
 * of the library per thread. */
#define _POSIX_C_SOURCE 199309L      /* clock_gettime under -std=c99 */
#include <math.h>
#include <string.h>
#include <time.h>

#include "wip_firmware.h"
/* no generated double header here: casadi_real is the firmware's (see wip_sil_plant.c) */
int wip_sil_plant(const double x[7], const double u[2], const double p[10], double dt,
                  double x_next[7]);
#if WIP_SINGLE
#include "wip_reference_f32.h"
#define REF_FN wip_reference_f32
#else
#include "wip_reference.h"
#define REF_FN wip_reference
#endif

/* the stops of wip_sil_run (wipcas.sim.sampled.SIL_STOPS) */
enum { SIL_COMPLETED = 0, SIL_FELL = 1, SIL_DIVERGED = 2, SIL_FAULT = 3, SIL_BUDGET = 4 };
/* the wall clock is read every SIL_CLOCK_EVERY samples (wipcas.sim.sampled.CLOCK_EVERY) */
#define SIL_CLOCK_EVERY 256

static double sil_now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static wip_ctx s_ctx;

int wip_sil_precision_bytes(void) { return (int)sizeof(wip_real); }

/* wip_init with the fields of wip_config as doubles (dt, tau_max, fall_limit,
 * input_limit, c[0..WIP_N_C-1]); returns its status, *bad_field its field index. */
int wip_sil_init(const double *values, int n_values, int *bad_field)
{
    wip_config cfg;
    int i, st;
    if (n_values != WIP_N_CONFIG_FIELDS) {
        *bad_field = WIP_FIELD_NONE;
        return WIP_ERR_NULL;
    }
    cfg.dt = (wip_real)values[0];
    cfg.tau_max = (wip_real)values[1];
    cfg.fall_limit = (wip_real)values[2];
    cfg.input_limit = (wip_real)values[3];
    for (i = 0; i < WIP_N_C; i++)
        cfg.c[i] = (wip_real)values[WIP_FIELD_C + i];
    st = wip_init(&s_ctx, &cfg);
    *bad_field = s_ctx.bad_field;
    return st;
}

/* n_steps, n_saturated, n_rejected, n_adaptive_resets of the context */
void wip_sil_counters(unsigned long out[4])
{
    out[0] = s_ctx.n_steps;
    out[1] = s_ctx.n_saturated;
    out[2] = s_ctx.n_rejected;
    out[3] = s_ctx.n_adaptive_resets;
}

/* the adaptive state of the context (before the next wip_step), WIP_N_ADAPTIVE values */
int wip_sil_n_adaptive(void) { return WIP_N_ADAPTIVE; }

void wip_sil_adaptive(double a_out[WIP_N_ADAPTIVE])
{
    int i;
    for (i = 0; i < WIP_N_ADAPTIVE; i++)
        a_out[i] = (double)s_ctx.a[i];
}

/* the reference in firmware precision */
void wip_sil_reference(double t, double ref_out[WIP_N_REF])
{
    const casadi_real *arg[1];
    casadi_real *res[1];
    casadi_real tt = (casadi_real)t, ref[WIP_N_REF];
    int i;
    arg[0] = &tt;
    res[0] = ref;
    (void)REF_FN(arg, res, 0, 0, 0);
    for (i = 0; i < WIP_N_REF; i++)
        ref_out[i] = (double)ref[i];
}

/* one wip_step on double arrays: y and ref are rounded to wip_real */
int wip_sil_step(const double y_in[WIP_N_STATE], const double ref_in[WIP_N_REF], double tau_out[2])
{
    wip_real y[WIP_N_STATE], ref[WIP_N_REF], tau[WIP_N_TAU];
    int i, st;
    for (i = 0; i < WIP_N_STATE; i++)
        y[i] = (wip_real)y_in[i];
    for (i = 0; i < WIP_N_REF; i++)
        ref[i] = (wip_real)ref_in[i];
    st = wip_step(&s_ctx, y, ref, tau);
    tau_out[0] = (double)tau[0];
    tau_out[1] = (double)tau[1];
    return st;
}

/* a status after which the controller computes nothing any more */
int wip_sil_stopping(int st)
{
    return st == WIP_ERR_NULL || st == WIP_ERR_NOT_INIT || st == WIP_ERR_CONFIG;
}

/* The whole loop (see the top of the file) after a successful wip_sil_init.
 * Outputs every m-th sample k = j*m into row j of X (7), A (WIP_N_ADAPTIVE: the adaptive
 * state wip_step starts from), TAU (2), REF (7), ST;
 * the last sample reached (k_end, not necessarily on the grid) into x_end, tau_end,
 * ref_end, a_end, *st_end (for a fall or divergence: the state after the step, the torque
 * held over it); non-OK statuses into ev_k / ev_st (the first max_ev; *n_ev counts all).
 * After sample k (k > 0, k a multiple of SIL_CLOCK_EVERY, k < n) the wall time since the
 * call is compared with max_wall_s ([sim] max_wall_s): over it, the run stops there (budget).
 * Returns the stop (SIL_*); *k_end the sample index it refers to. */
int wip_sil_run(long n, double dt, long m, const double x0[7], const double p[10],
                const double *noise, long n_noise, long noise_per, long kick_k, double kick,
                double fall_limit, double div_limit, double max_wall_s,
                double *X, double *A, double *TAU, double *REF, int *ST,
                double x_end[7], double tau_end[2], double ref_end[7], double *a_end, int *st_end,
                long *ev_k, int *ev_st, long max_ev, long *n_ev, long *k_end)
{
    double x[7], xn[7], y[7], ref[7], tau[2];
    long k, j, idx;
    int i, st = WIP_OK, stop = SIL_COMPLETED;
    const double deadline = sil_now() + max_wall_s;
    memcpy(x, x0, sizeof x);
    *n_ev = 0;
    for (k = 0; ; k++) {
        if (k == kick_k)
            x[6] += kick;
        wip_sil_reference((double)k * dt, ref);
        if (noise) {
            idx = k / noise_per;
            if (idx > n_noise - 1)
                idx = n_noise - 1;
            for (i = 0; i < 7; i++)
                y[i] = x[i] + noise[idx * 7 + i];
        } else {
            memcpy(y, x, sizeof y);
        }
        if (k % m == 0)
            wip_sil_adaptive(A + (long)WIP_N_ADAPTIVE * (k / m));
        st = wip_sil_step(y, ref, tau);
        if (k % m == 0) {
            j = k / m;
            memcpy(X + 7 * j, x, sizeof x);
            memcpy(TAU + 2 * j, tau, sizeof tau);
            memcpy(REF + 7 * j, ref, sizeof ref);
            ST[j] = st;
        }
        if (st != WIP_OK) {
            if (*n_ev < max_ev) {
                ev_k[*n_ev] = k;
                ev_st[*n_ev] = st;
            }
            (*n_ev)++;
            if (wip_sil_stopping(st)) {
                stop = SIL_FAULT;
                break;
            }
        }
        if (k == n)
            break;
        if (k > 0 && k % SIL_CLOCK_EVERY == 0 && sil_now() > deadline) {
            stop = SIL_BUDGET;
            break;
        }
        if (wip_sil_plant(x, tau, p, dt, xn) != 0) {
            stop = SIL_DIVERGED;
            k++;
            break;
        }
        memcpy(x, xn, sizeof x);
        for (i = 0; i < 7; i++)
            if (!(fabs(x[i]) <= div_limit))       /* also NaN */
                stop = SIL_DIVERGED;
        if (stop == SIL_COMPLETED && fabs(x[3]) >= fall_limit)
            stop = SIL_FELL;
        if (stop != SIL_COMPLETED) {
            k++;
            break;
        }
    }
    memcpy(x_end, x, sizeof x);
    memcpy(tau_end, tau, sizeof tau);
    memcpy(ref_end, ref, sizeof ref);
    wip_sil_adaptive(a_end);
    *st_end = st;
    *k_end = k;
    return stop;
}
