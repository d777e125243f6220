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
 * input_limit, c[0..WIP_N_C-1], with sensors sens[0..WIP_N_SENS-1]); returns its status, *bad_field its field index. */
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
#if WIP_HAS_SENSORS
    for (i = 0; i < WIP_N_SENS; i++)
        cfg.sens[i] = (wip_real)values[WIP_FIELD_SENS + i];
#endif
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

/* the state after a plant step: SIL_DIVERGED (not finite or |x_i| > div_limit), SIL_FELL
 * (|theta| >= fall_limit) or SIL_COMPLETED to go on */
static int sil_physics(const double x[7], double div_limit, double fall_limit)
{
    int i;
    for (i = 0; i < 7; i++)
        if (!(fabs(x[i]) <= div_limit))       /* also NaN */
            return SIL_DIVERGED;
    return fabs(x[3]) >= fall_limit ? SIL_FELL : SIL_COMPLETED;
}

/* after sample k's controller call with status st: the stop (SIL_FAULT for a stopping
 * status, SIL_COMPLETED at the last sample n, SIL_BUDGET when the wall clock, read every
 * SIL_CLOCK_EVERY samples, is past the deadline) or -1 to go on; a non-OK status goes
 * into ev_k / ev_st (the first max_ev; *n_ev counts all) (wipcas.sim.sampled._sample_end,
 * in the same order) */
static int sil_sample_end(int st, long k, long n, double deadline, long *ev_k, int *ev_st,
                          long max_ev, long *n_ev)
{
    if (st != WIP_OK) {
        if (*n_ev < max_ev) {
            ev_k[*n_ev] = k;
            ev_st[*n_ev] = st;
        }
        (*n_ev)++;
        if (wip_sil_stopping(st))
            return SIL_FAULT;
    }
    if (k == n)
        return SIL_COMPLETED;
    if (k > 0 && k % SIL_CLOCK_EVERY == 0 && sil_now() > deadline)
        return SIL_BUDGET;
    return -1;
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
    int i, st = WIP_OK, stop = SIL_COMPLETED, end;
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
        if ((end = sil_sample_end(st, k, n, deadline, ev_k, ev_st, max_ev, n_ev)) >= 0) {
            stop = end;
            break;
        }
        if (wip_sil_plant(x, tau, p, dt, xn) != 0) {
            stop = SIL_DIVERGED;
            k++;
            break;
        }
        memcpy(x, xn, sizeof x);
        stop = sil_physics(x, div_limit, fall_limit);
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

/* ------------------------------------------------------------------ the sensor loop (issue 16)
 * With [sensors] (the firmware has wip_step_sensors), at t_k = k*dt, k = 0..n (notes/core16.md,
 * wipcas.sim.sampled._run_sensor_loop is its Python twin, same order, same numbers):
 *   push:  if k == kick_k: xa[6] += kick
 *   xa_dot, -, cur = wip_sensor_plant(xa, u_plant, p, mp)         at t_k- (peak current)
 *   ref  = wip_reference[_f32](t_k)
 *   k % imu_per == 0: gyro, accel = clip(wip_imu(xa[:7], xa_dot[:7], p, h) + err[k / imu_per])
 *   k % enc_per == 0: counts = floor(xa[7:9] * cpr / (2 pi))  (int64; the firmware gets int32)
 *   cmd, st = wip_step_sensors(gyro, accel, counts, v_bat = mp[4])
 *   u_applied = delay ? cmd_prev : cmd;  cmd_prev = cmd
 *   the electrical lag (lag_a, lag_b of wipcas.model.motors.lag_coefficients; both 0: none):
 *     u_inst = f, u_plant = c + (f - c) lag_b, f = c + (f - c) lag_a, c = clip(u_applied)
 *     (none: u_inst = u_plant = u_applied)
 *   -, tau_m, cur = wip_sensor_plant(xa, u_inst, p, mp)           at t_k+ (recorded)
 *   k == n: stop; a stopping status: stop (firmware fault)
 *   xa = wip_sensor_plant_step(xa, u_plant, p, mp, dt)            (double RK4, ZOH)
 *   divergence and fall tests on xa[:7] */
#if WIP_HAS_SENSORS
#include <stdint.h>
#include "wip_sil_sensors.h"
#endif

int wip_sil_has_sensors(void) { return WIP_HAS_SENSORS; }
int wip_sil_has_motors(void) { return WIP_HAS_MOTORS; }

#if WIP_HAS_SENSORS
/* the encoder counter as the firmware's int32 register holds it (modulo 2^32) */
static long long wip_sil_wrap32(long long c)
{
    unsigned long long u = (unsigned long long)c & 0xFFFFFFFFull;
    return u <= 0x7FFFFFFFull ? (long long)u : (long long)u - 4294967296ll;
}
#endif

/* wip_estimator_reset(pose) of the context */
int wip_sil_estimator_reset(const double pose[3])
{
#if WIP_HAS_SENSORS
    wip_real p[3];
    int i;
    for (i = 0; i < 3; i++)
        p[i] = (wip_real)pose[i];
    return wip_estimator_reset(&s_ctx, p);
#else
    (void)pose;
    return WIP_ERR_NULL;
#endif
}

/* one wip_step_sensors on doubles (rounded to wip_real) and int64 counters (wrapped to
 * int32): out[2] = duties (with motors) or torques */
int wip_sil_step_sensors(const double gyro[3], const double accel[3], const long long enc[2],
                         double v_bat, const double ref_in[WIP_N_REF], double out[2])
{
#if WIP_HAS_SENSORS
    wip_sensors s;
    wip_real ref[WIP_N_REF], o[WIP_N_TAU];
    int i, st;
    for (i = 0; i < 3; i++) {
        s.gyro[i] = (wip_real)gyro[i];
        s.accel[i] = (wip_real)accel[i];
    }
    s.enc[0] = (int32_t)wip_sil_wrap32(enc[0]);
    s.enc[1] = (int32_t)wip_sil_wrap32(enc[1]);
    s.v_bat = (wip_real)v_bat;
    for (i = 0; i < WIP_N_REF; i++)
        ref[i] = (wip_real)ref_in[i];
    st = wip_step_sensors(&s_ctx, &s, ref, o);
    out[0] = (double)o[0];
    out[1] = (double)o[1];
    return st;
#else
    (void)gyro; (void)accel; (void)enc; (void)v_bat; (void)ref_in;
    out[0] = out[1] = 0.0;
    return WIP_ERR_NULL;
#endif
}

/* the estimate (NaN before the first accepted sample) and the last commanded torques */
void wip_sil_estimate(double y_hat[7], double tau_cmd[2])
{
    int i;
#if WIP_HAS_SENSORS
    const wip_real *e = wip_estimate(&s_ctx);
    for (i = 0; i < 7; i++)
        y_hat[i] = e ? (double)e[i] : (double)NAN;
    tau_cmd[0] = (double)s_ctx.u_prev[0];
    tau_cmd[1] = (double)s_ctx.u_prev[1];
#else
    for (i = 0; i < 7; i++)
        y_hat[i] = (double)NAN;
    tau_cmd[0] = tau_cmd[1] = (double)NAN;
#endif
}

/* The sensor loop (see above) after wip_sil_init and wip_sil_estimator_reset.  mp: the true
 * motor (9, or NULL without motors); gyro_err/accel_err: n_imu x 3 error streams; every m-th
 * sample k = j*m into row j of X (7), A, CMD (2), REF (7), ST, SENS (8: gyro, accel, counts),
 * YHAT (7), TAUCMD (2), TAUM (2), CUR (2); last[21] = SENS, YHAT, TAUCMD, TAUM, CUR of the
 * last recorded sample (grid or k == n); *peak the largest |current| at t_k- and t_k+.
 * The wall-clock budget max_wall_s is checked as in wip_sil_run. */
int wip_sil_run_sensors(long n, double dt, long m, const double x0[7], const double p[10],
                        const double *mp_in, long delay, double lag_a, double lag_b, double h,
                        const double *gyro_err, const double *accel_err, long n_imu,
                        long imu_per, long enc_per, double gyro_range, double accel_range,
                        double cpr, long kick_k, double kick, double fall_limit,
                        double div_limit, double max_wall_s, double *X, double *A, double *CMD, double *REF,
                        int *ST, double *SENS, double *YHAT, double *TAUCMD, double *TAUM,
                        double *CUR, double x_end[7], double cmd_end[2], double ref_end[7],
                        double *a_end, int *st_end, double last[21], double *peak,
                        long *ev_k, int *ev_st, long max_ev, long *n_ev, long *k_end)
{
#if WIP_HAS_SENSORS
    double xa[9], xn[9], xa_dot[9], tau_m[2], cur[2], ref[7], cmd[2] = {0.0, 0.0};
    double u_applied[2] = {0.0, 0.0}, cmd_prev[2] = {0.0, 0.0}, mp[9];
    /* the duty the plant holds over the sample, the motor's at t_k+, the lagged duty */
    double u_plant[2] = {0.0, 0.0}, u_inst[2], f_duty[2] = {0.0, 0.0}, c_duty;
    const int lagged = lag_a != 0.0 || lag_b != 0.0;
    double gyro[3] = {0.0, 0.0, 0.0}, accel[3] = {0.0, 0.0, 0.0}, g_true[3], a_true[3];
    double y_hat[7], tau_cmd[2], pk = 0.0, v_bat;
    long long counts[2] = {0, 0};
    long k, j;
    int i, st = WIP_OK, stop = SIL_COMPLETED, grid, end;
    const double deadline = sil_now() + max_wall_s;
    for (i = 0; i < 9; i++)
        mp[i] = mp_in ? mp_in[i] : 0.0;
    v_bat = mp[4];
    memcpy(xa, x0, 7 * sizeof(double));
    xa[7] = xa[8] = 0.0;
    *n_ev = 0;
    if (n_imu < 1)
        return SIL_FAULT;
    for (k = 0; ; k++) {
        if (k == kick_k)
            xa[6] += kick;
        if (wip_sil_sensor_rates(xa, u_plant, p, mp, xa_dot, tau_m, cur) != 0) {
            stop = SIL_DIVERGED;
            break;
        }
        for (i = 0; i < 2; i++)
            if (fabs(cur[i]) > pk)
                pk = fabs(cur[i]);
        wip_sil_reference((double)k * dt, ref);
        grid = (k % m == 0);
        if (grid)
            wip_sil_adaptive(A + (long)WIP_N_ADAPTIVE * (k / m));
        if (k % imu_per == 0) {
            long jj = k / imu_per;
            if (jj > n_imu - 1)
                jj = n_imu - 1;
            (void)wip_sil_imu(xa, xa_dot, p, h, g_true, a_true);
            for (i = 0; i < 3; i++) {
                double g = g_true[i] + gyro_err[3 * jj + i], a = a_true[i] + accel_err[3 * jj + i];
                gyro[i] = g < -gyro_range ? -gyro_range : (g > gyro_range ? gyro_range : g);
                accel[i] = a < -accel_range ? -accel_range : (a > accel_range ? accel_range : a);
            }
        }
        if (k % enc_per == 0)
            for (i = 0; i < 2; i++)
                counts[i] = (long long)floor(xa[7 + i] * cpr / 6.283185307179586);  /* 2 pi */
        st = wip_sil_step_sensors(gyro, accel, counts, v_bat, ref, cmd);
        if (delay == 0) {
            u_applied[0] = cmd[0];
            u_applied[1] = cmd[1];
        } else {
            u_applied[0] = cmd_prev[0];
            u_applied[1] = cmd_prev[1];
        }
        cmd_prev[0] = cmd[0];
        cmd_prev[1] = cmd[1];
        for (i = 0; i < 2; i++) {             /* the electrical lag (wipcas.model.motors) */
            if (lagged) {
                c_duty = u_applied[i] < -1.0 ? -1.0 : (u_applied[i] > 1.0 ? 1.0 : u_applied[i]);
                u_inst[i] = f_duty[i];
                u_plant[i] = c_duty + (f_duty[i] - c_duty) * lag_b;
                f_duty[i] = c_duty + (f_duty[i] - c_duty) * lag_a;
            } else {
                u_inst[i] = u_plant[i] = u_applied[i];
            }
        }
        (void)wip_sil_sensor_rates(xa, u_inst, p, mp, xn, tau_m, cur);
        for (i = 0; i < 2; i++)
            if (fabs(cur[i]) > pk)
                pk = fabs(cur[i]);
        if (grid || k == n) {
            wip_sil_estimate(y_hat, tau_cmd);
            for (i = 0; i < 3; i++) {
                last[i] = gyro[i];
                last[3 + i] = accel[i];
            }
            last[6] = (double)counts[0];
            last[7] = (double)counts[1];
            memcpy(last + 8, y_hat, sizeof y_hat);
            memcpy(last + 15, tau_cmd, sizeof tau_cmd);
            memcpy(last + 17, tau_m, sizeof tau_m);
            memcpy(last + 19, cur, sizeof cur);
        }
        if (grid) {
            j = k / m;
            memcpy(X + 7 * j, xa, 7 * sizeof(double));
            memcpy(CMD + 2 * j, cmd, sizeof cmd);
            memcpy(REF + 7 * j, ref, sizeof ref);
            ST[j] = st;
            memcpy(SENS + 8 * j, last, 8 * sizeof(double));
            memcpy(YHAT + 7 * j, last + 8, 7 * sizeof(double));
            memcpy(TAUCMD + 2 * j, last + 15, 2 * sizeof(double));
            memcpy(TAUM + 2 * j, last + 17, 2 * sizeof(double));
            memcpy(CUR + 2 * j, last + 19, 2 * sizeof(double));
        }
        if ((end = sil_sample_end(st, k, n, deadline, ev_k, ev_st, max_ev, n_ev)) >= 0) {
            stop = end;
            break;
        }
        if (wip_sil_sensor_step(xa, u_plant, p, mp, dt, xn) != 0) {
            stop = SIL_DIVERGED;
            k++;
            break;
        }
        memcpy(xa, xn, sizeof xa);
        stop = sil_physics(xa, div_limit, fall_limit);
        if (stop != SIL_COMPLETED) {
            k++;
            break;
        }
    }
    memcpy(x_end, xa, 7 * sizeof(double));
    memcpy(cmd_end, cmd, sizeof cmd);
    memcpy(ref_end, ref, sizeof ref);
    wip_sil_adaptive(a_end);
    *st_end = st;
    *k_end = k;
    *peak = pk;
    return stop;
#else
    (void)n; (void)dt; (void)m; (void)x0; (void)p; (void)mp_in; (void)delay; (void)h;
    (void)lag_a; (void)lag_b;
    (void)gyro_err; (void)accel_err; (void)n_imu; (void)imu_per; (void)enc_per;
    (void)gyro_range; (void)accel_range; (void)cpr; (void)kick_k; (void)kick;
    (void)fall_limit; (void)div_limit; (void)max_wall_s; (void)X; (void)A; (void)CMD; (void)REF;
    (void)ST;
    (void)SENS; (void)YHAT; (void)TAUCMD; (void)TAUM; (void)CUR; (void)x_end; (void)cmd_end;
    (void)ref_end; (void)a_end; (void)st_end; (void)last; (void)peak; (void)ev_k; (void)ev_st;
    (void)max_ev;
    *n_ev = 0;
    *k_end = 0;
    return SIL_FAULT;
#endif
}
