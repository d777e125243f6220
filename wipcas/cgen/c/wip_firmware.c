/* wip_firmware.c: see wip_firmware.h. */
#include "wip_firmware.h"

#include <math.h>   /* isfinite (a macro: no libm call) */

#define CAT2(a, b) a##b
#define CAT(a, b) CAT2(a, b)
#if WIP_SINGLE
#include "wip_controller_step_f32.h"
#define CTRL_STEP  wip_controller_step_f32
#define CTRL_INIT  wip_controller_init_f32
#define CTRL_SZ(n) wip_controller_step_f32_SZ_##n
#define INIT_SZ(n) wip_controller_init_f32_SZ_##n
#define WR(x) x##f
#define PSUF _f32
#else
#include "wip_controller_step.h"
#define CTRL_STEP  wip_controller_step
#define CTRL_INIT  wip_controller_init
#define CTRL_SZ(n) wip_controller_step_SZ_##n
#define INIT_SZ(n) wip_controller_init_SZ_##n
#define WR(x) x
#define PSUF
#endif

#if WIP_HAS_SENSORS
#if WIP_SINGLE
#include "wip_estimator_f32.h"
#else
#include "wip_estimator.h"
#endif
#define EST_STEP CAT(WIP_EST_STEP, PSUF)
#define EST_INIT CAT(WIP_EST_INIT, PSUF)
#define EST_SZ(n) CAT(CAT(EST_STEP, _SZ_), n)
#define ESTI_SZ(n) CAT(CAT(EST_INIT, _SZ_), n)
#if WIP_HAS_MOTORS
#if WIP_SINGLE
#include "wip_motor_f32.h"
#else
#include "wip_motor.h"
#endif
#define MOTOR_DUTY CAT(wip_motor_duty, PSUF)
#define MOT_SZ(n) CAT(CAT(MOTOR_DUTY, _SZ_), n)
#else
#define MOT_SZ(n) 0
#endif
#else
#define EST_SZ(n) 0
#define ESTI_SZ(n) 0
#define MOT_SZ(n) 0
#endif

#define WIP_MAGIC 0x57495031u  /* "WIP1" */
#define MAX2(a, b) ((a) > (b) ? (a) : (b))
#define SZ1(x) MAX2((x), 1)    /* no zero-length arrays */
#define ABS(x) ((x) < 0 ? -(x) : (x))

/* CasADi work arrays, sized from the generated *_SZ_* macros (static, not reentrant). */
#define SZ_ALL(n) MAX2(MAX2(CTRL_SZ(n), INIT_SZ(n)), MAX2(MAX2(EST_SZ(n), ESTI_SZ(n)), MOT_SZ(n)))
static const casadi_real *s_arg[SZ1(SZ_ALL(ARG))];
static casadi_real *s_res[SZ1(SZ_ALL(RES))];
static casadi_int s_iw[SZ1(SZ_ALL(IW))];
static casadi_real s_w[SZ1(SZ_ALL(W))];
static casadi_real s_tau[WIP_N_TAU];
static casadi_real s_a_next[WIP_N_ADAPTIVE];

typedef char wip_real_is_casadi_real[(sizeof(wip_real) == sizeof(casadi_real)) ? 1 : -1];

static unsigned long s_rejected_null_ctx;  /* wip_step calls with ctx == NULL */

unsigned long wip_n_rejected_null_ctx(void) { return s_rejected_null_ctx; }

/* the fields of wip_config with their ranges (wip_controller_dims.h) */
#define FIELD_NAME(name, lo, hi) name,
#define FIELD_LO(name, lo, hi) (wip_real)(lo),
#define FIELD_HI(name, lo, hi) (wip_real)(hi),
static const char *const s_field_name[WIP_N_CONFIG_FIELDS] = { WIP_CONFIG_FIELDS(FIELD_NAME) };
static const wip_real s_field_lo[WIP_N_CONFIG_FIELDS] = { WIP_CONFIG_FIELDS(FIELD_LO) };
static const wip_real s_field_hi[WIP_N_CONFIG_FIELDS] = { WIP_CONFIG_FIELDS(FIELD_HI) };
#if WIP_HAS_SENSORS
typedef char wip_config_fields_match[(WIP_N_CONFIG_FIELDS == WIP_FIELD_SENS + WIP_N_SENS) ? 1 : -1];
#else
typedef char wip_config_fields_match[(WIP_N_CONFIG_FIELDS == WIP_FIELD_C + WIP_N_C) ? 1 : -1];
#endif

static wip_real field_value(const wip_config *cfg, int i)
{
    switch (i) {
    case WIP_FIELD_DT: return cfg->dt;
    case WIP_FIELD_TAU_MAX: return cfg->tau_max;
    case WIP_FIELD_FALL_LIMIT: return cfg->fall_limit;
    case WIP_FIELD_INPUT_LIMIT: return cfg->input_limit;
    default:
#if WIP_HAS_SENSORS
        if (i >= WIP_FIELD_SENS)
            return cfg->sens[i - WIP_FIELD_SENS];
#endif
        return cfg->c[i - WIP_FIELD_C];
    }
}

int wip_config_check(const wip_config *cfg, int *bad_field)
{
    int i, bad = WIP_FIELD_NONE;
    if (!cfg)
        return WIP_ERR_NULL;
    for (i = 0; i < WIP_N_CONFIG_FIELDS; i++) {
        wip_real v = field_value(cfg, i);
        if (!(v >= s_field_lo[i] && v <= s_field_hi[i])) {   /* false for NaN */
            bad = i;
            break;
        }
    }
#ifdef WIP_SENS_F_C
    /* the estimator's crossover must lie below half the sample rate */
    if (bad == WIP_FIELD_NONE && !(WR(2.0) * cfg->sens[WIP_SENS_F_C] * cfg->dt < WR(1.0)))
        bad = WIP_FIELD_SENS + WIP_SENS_F_C;
#endif
    if (bad_field)
        *bad_field = bad;
    return bad == WIP_FIELD_NONE ? WIP_OK : WIP_ERR_CONFIG;
}

const char *wip_config_field_name(int field)
{
    if (field == WIP_FIELD_NONE)
        return "none";
    if (field < 0 || field >= WIP_N_CONFIG_FIELDS)
        return "unknown";
    return s_field_name[field];
}

/* ctx->a = wip_controller_init(c) */
static int adaptive_init(wip_ctx *ctx, const wip_config *cfg)
{
    int i;
    s_arg[0] = cfg->c;
    s_res[0] = s_a_next;
    if (CTRL_INIT(s_arg, s_res, s_iw, s_w, 0) != 0)
        return WIP_ERR_NUMERIC;
    for (i = 0; i < WIP_N_ADAPTIVE; i++)
        if (!isfinite(s_a_next[i]))
            return WIP_ERR_NUMERIC;
    for (i = 0; i < WIP_N_ADAPTIVE; i++)
        ctx->a[i] = s_a_next[i];
    return WIP_OK;
}

/* one controller step from ctx->a with ctx's configuration into the scratch arrays s_tau and
 * s_a_next (ctx->a is not changed); 1 if it ran and both are finite, else 0 */
static int controller_step(const wip_ctx *ctx, const wip_real *y, const wip_real *ref)
{
    int i;
    wip_real dt = ctx->cfg.dt;
    s_arg[0] = y;
    s_arg[1] = ref;
    s_arg[2] = ctx->a;
    s_arg[3] = &dt;
    s_arg[4] = ctx->cfg.c;
    s_res[0] = s_tau;
    s_res[1] = s_a_next;
    if (CTRL_STEP(s_arg, s_res, s_iw, s_w, 0) != 0)
        return 0;
    if (!isfinite(s_tau[0]) || !isfinite(s_tau[1]))
        return 0;
    for (i = 0; i < WIP_N_ADAPTIVE; i++)
        if (!isfinite(s_a_next[i]))
            return 0;
    return 1;
}

/* the controller at y = dev in every state, ref = 0, a = ctx->a; results to the scratch
 * arrays only (ctx->a is not changed).  WIP_OK if tau and a_next are finite. */
static int trial_step(const wip_ctx *ctx, wip_real dev)
{
    int i;
    wip_real y[WIP_N_STATE], ref[WIP_N_REF];
    for (i = 0; i < WIP_N_STATE; i++)
        y[i] = dev;
    for (i = 0; i < WIP_N_REF; i++)
        ref[i] = WR(0.0);
    return controller_step(ctx, y, ref) ? WIP_OK : WIP_ERR_INIT_NUMERIC;
}

/* a configuration in range can still overflow the controller in float (e.g. large gains
 * with a tiny wheel inertia): then no wip_step could ever compute a torque */
static int trial_steps(const wip_ctx *ctx)
{
    int st = trial_step(ctx, WR(0.0));
    if (st == WIP_OK)
        st = trial_step(ctx, (wip_real)WIP_TRIAL_DEVIATION);
    if (st == WIP_OK)
        st = trial_step(ctx, -(wip_real)WIP_TRIAL_DEVIATION);
    return st;
}

/* field by field: a struct assignment of this size becomes a memcpy call */
static void copy_config(wip_config *dst, const wip_config *src)
{
    int i;
    dst->dt = src->dt;
    dst->tau_max = src->tau_max;
    dst->fall_limit = src->fall_limit;
    dst->input_limit = src->input_limit;
    for (i = 0; i < WIP_N_C; i++)
        dst->c[i] = src->c[i];
#if WIP_HAS_SENSORS
    for (i = 0; i < WIP_N_SENS; i++)
        dst->sens[i] = src->sens[i];
#endif
}

#if WIP_HAS_SENSORS
static void estimator_clear(wip_ctx *ctx)
{
    int i;
    for (i = 0; i < WIP_N_Z; i++)
        ctx->z[i] = WR(0.0);
    for (i = 0; i < WIP_N_STATE; i++)
        ctx->y_hat[i] = WR(0.0);
    ctx->u_prev[0] = ctx->u_prev[1] = WR(0.0);
    ctx->enc_prev[0] = ctx->enc_prev[1] = 0;
    ctx->est_ready = 0;
}
#endif

int wip_init(wip_ctx *ctx, const wip_config *cfg)
{
    int st;
    if (!ctx)
        return WIP_ERR_NULL;
    ctx->magic = 0u;
    ctx->n_steps = ctx->n_saturated = ctx->n_rejected = ctx->n_adaptive_resets = 0ul;
    ctx->bad_field = WIP_FIELD_NONE;
#if WIP_HAS_SENSORS
    estimator_clear(ctx);
    ctx->pose0[0] = ctx->pose0[1] = ctx->pose0[2] = WR(0.0);
#endif
    if (!cfg)
        return ctx->last_status = WIP_ERR_NULL;
    if (cfg != &ctx->cfg)
        copy_config(&ctx->cfg, cfg);
    st = wip_config_check(&ctx->cfg, &ctx->bad_field);   /* the copy: what wip_step will use */
    if (st == WIP_OK)
        st = adaptive_init(ctx, &ctx->cfg);
    if (st == WIP_OK)
        st = trial_steps(ctx);
    if (st != WIP_OK)
        return ctx->last_status = st;
    ctx->last_status = WIP_OK;
    ctx->magic = WIP_MAGIC;
    return WIP_OK;
}

int wip_reset_adaptive(wip_ctx *ctx)
{
    int st;
    if (!ctx)
        return WIP_ERR_NULL;
    if (ctx->magic != WIP_MAGIC)
        return WIP_ERR_NOT_INIT;
    if (wip_config_check(&ctx->cfg, &ctx->bad_field) != WIP_OK)
        return WIP_ERR_CONFIG;
    st = adaptive_init(ctx, &ctx->cfg);
    if (st == WIP_OK)
        ctx->n_adaptive_resets++;
    return st;
}

/* ctx == NULL is counted in s_rejected_null_ctx, everything else in ctx */
static int reject(wip_ctx *ctx, wip_real *tau, int status)
{
    if (tau) {
        tau[0] = WR(0.0);
        tau[1] = WR(0.0);
    }
    if (ctx) {
        ctx->last_status = status;
        ctx->n_rejected++;
    } else {
        s_rejected_null_ctx++;
    }
    return status;
}

static int control(wip_ctx *ctx, const wip_real *y, const wip_real *ref, wip_real *tau);

#if WIP_HAS_SENSORS
/* out = 0 for a rejection that control() has already counted */
static int reject_quiet(wip_ctx *ctx, wip_real *out, int status)
{
    (void)ctx;
    out[0] = WR(0.0);
    out[1] = WR(0.0);
    return status;
}
#endif

int wip_step(wip_ctx *ctx, const wip_real y[WIP_N_STATE], const wip_real ref[WIP_N_REF],
             wip_real tau[WIP_N_TAU])
{
    int i;
    if (!ctx || !y || !ref || !tau)
        return reject(ctx, tau, WIP_ERR_NULL);
    if (ctx->magic != WIP_MAGIC)
        return reject(ctx, tau, WIP_ERR_NOT_INIT);
    /* ctx->cfg is re-validated at every call: a value changed after wip_init
     * (by accident or memory corruption) is refused, never used */
    if (wip_config_check(&ctx->cfg, &ctx->bad_field) != WIP_OK)
        return reject(ctx, tau, WIP_ERR_CONFIG);
    for (i = 0; i < WIP_N_STATE; i++)
        if (!isfinite(y[i]))
            return reject(ctx, tau, WIP_ERR_Y_NONFINITE);
    for (i = 0; i < WIP_N_REF; i++)
        if (!isfinite(ref[i]))
            return reject(ctx, tau, WIP_ERR_REF_NONFINITE);
    return control(ctx, y, ref, tau);
}

/* wip_step after the NULL, NOT_INIT, CONFIG and finiteness checks of y and ref (shared with
 * wip_step_sensors): ranges, fall, adaptive state, the controller step, saturation */
static int control(wip_ctx *ctx, const wip_real *y, const wip_real *ref, wip_real *tau)
{
    int i, sat = 0;
    wip_real lim = ctx->cfg.input_limit;
    for (i = 0; i < WIP_N_STATE; i++)
        if (ABS(y[i]) > lim)
            return reject(ctx, tau, WIP_ERR_RANGE);
    for (i = 0; i < WIP_N_REF; i++)
        if (ABS(ref[i]) > lim)
            return reject(ctx, tau, WIP_ERR_RANGE);
    if (ABS(y[3]) >= ctx->cfg.fall_limit)
        return reject(ctx, tau, WIP_ERR_FALLEN);
    /* a non-finite adaptive state cannot recover by itself: reset it */
    for (i = 0; i < WIP_N_ADAPTIVE; i++)
        if (!isfinite(ctx->a[i])) {
            int st = wip_reset_adaptive(ctx);
            return reject(ctx, tau, st == WIP_OK ? WIP_ERR_ADAPTIVE_RESET : st);
        }

    if (!controller_step(ctx, y, ref))
        return reject(ctx, tau, WIP_ERR_NUMERIC);

    for (i = 0; i < WIP_N_ADAPTIVE; i++)
        ctx->a[i] = s_a_next[i];
    lim = ctx->cfg.tau_max;
    for (i = 0; i < WIP_N_TAU; i++) {
        wip_real v = s_tau[i];
        if (v > lim) { v = lim; sat = 1; }
        else if (v < -lim) { v = -lim; sat = 1; }
        tau[i] = v;
    }
    ctx->n_steps++;
    if (sat)
        ctx->n_saturated++;
    ctx->last_status = WIP_OK;
    return WIP_OK;
}

#if WIP_HAS_SENSORS
static casadi_real s_z_next[WIP_N_Z];
static casadi_real s_y_hat[WIP_N_STATE];
static casadi_real s_q[WIP_N_Q];
static casadi_real s_meas[WIP_N_MEAS];

/* 2 pi: counts -> wheel angle */
#define TWO_PI WR(6.283185307179586)

/* the encoder counter's change since the previous accepted sample; int32 arithmetic modulo
 * 2^32, so a counter that wraps between two samples gives the right small difference */
static int32_t count_delta(int32_t now, int32_t prev)
{
    uint32_t d = (uint32_t)now - (uint32_t)prev;
    return d <= 0x7FFFFFFFu ? (int32_t)d : -(int32_t)(0xFFFFFFFFu - d) - 1;
}

/* the sensor checks of wip_step_sensors (module-independent of the estimator): WIP_OK or the
 * status; *dl, *dr the count differences (0 before the first accepted sample) */
static int sensor_checks(wip_ctx *ctx, const wip_sensors *s, int32_t *dl, int32_t *dr)
{
    const wip_real *sens = ctx->cfg.sens;
    wip_real gr = sens[WIP_SENS_GYRO_RANGE], ar = sens[WIP_SENS_ACCEL_RANGE];
    wip_real n2 = WR(0.0), dead;
    wip_real quarter = WR(0.25) * sens[WIP_SENS_CPR];
    int i, zero = 1;
    for (i = 0; i < 3; i++)
        if (!isfinite(s->gyro[i]) || !isfinite(s->accel[i]))
            return WIP_ERR_SENSOR_NONFINITE;
#if WIP_HAS_MOTORS
    if (!isfinite(s->v_bat))
        return WIP_ERR_SENSOR_NONFINITE;
#endif
    for (i = 0; i < 3; i++)
        if (ABS(s->gyro[i]) >= gr || ABS(s->accel[i]) >= ar)
            return WIP_ERR_IMU_SATURATED;
    for (i = 0; i < 3; i++) {
        if (s->gyro[i] != WR(0.0) || s->accel[i] != WR(0.0))
            zero = 0;
        n2 += s->accel[i] * s->accel[i];
    }
    dead = (wip_real)WIP_DEAD_ACCEL_FRACTION * ctx->cfg.c[WIP_C_G];
    if (zero || n2 < dead * dead)
        return WIP_ERR_IMU_DEAD;
    *dl = *dr = 0;
    if (ctx->est_ready) {
        *dl = count_delta(s->enc[0], ctx->enc_prev[0]);
        *dr = count_delta(s->enc[1], ctx->enc_prev[1]);
        if (ABS((wip_real)*dl) > quarter || ABS((wip_real)*dr) > quarter) {
            ctx->enc_prev[0] = s->enc[0];      /* re-synchronise: count from this reading */
            ctx->enc_prev[1] = s->enc[1];
            return WIP_ERR_ENCODER_JUMP;
        }
    }
#if WIP_HAS_MOTORS
    if (s->v_bat < sens[WIP_SENS_V_BAT_MIN] || s->v_bat > ctx->cfg.input_limit)
        return WIP_ERR_VBAT;
#endif
    return WIP_OK;
}

/* the estimator on this sample: z = init(meas, pose0, q) first if not ready, then
 * (z, y_hat) = step(z, meas, u_prev, q), committed to ctx only if everything is finite */
static int estimate(wip_ctx *ctx, const wip_sensors *s, int32_t dl, int32_t dr)
{
    int i;
    const wip_config *cfg = &ctx->cfg;
    for (i = 0; i < 3; i++) {
        s_meas[i] = s->gyro[i];
        s_meas[3 + i] = s->accel[i];
    }
    s_meas[6] = (wip_real)dl;
    s_meas[7] = (wip_real)dr;
    WIP_EST_FILL_Q(cfg, s_q);
    if (!ctx->est_ready) {          /* ctx->z is only meaningful once est_ready is set */
        s_arg[0] = s_meas;
        s_arg[1] = ctx->pose0;
        s_arg[2] = s_q;
        s_res[0] = s_z_next;
        if (EST_INIT(s_arg, s_res, s_iw, s_w, 0) != 0)
            return WIP_ERR_NUMERIC;
        for (i = 0; i < WIP_N_Z; i++) {
            if (!isfinite(s_z_next[i]))
                return WIP_ERR_NUMERIC;
            ctx->z[i] = s_z_next[i];
        }
    }
    s_arg[0] = ctx->z;
    s_arg[1] = s_meas;
    s_arg[2] = ctx->u_prev;
    s_arg[3] = s_q;
    s_res[0] = s_z_next;
    s_res[1] = s_y_hat;
    if (EST_STEP(s_arg, s_res, s_iw, s_w, 0) != 0)
        return WIP_ERR_NUMERIC;
    for (i = 0; i < WIP_N_Z; i++)
        if (!isfinite(s_z_next[i]))
            return WIP_ERR_NUMERIC;
    for (i = 0; i < WIP_N_STATE; i++)
        if (!isfinite(s_y_hat[i]))
            return WIP_ERR_NUMERIC;
    for (i = 0; i < WIP_N_Z; i++)
        ctx->z[i] = s_z_next[i];
    for (i = 0; i < WIP_N_STATE; i++)
        ctx->y_hat[i] = s_y_hat[i];
    ctx->enc_prev[0] = s->enc[0];
    ctx->enc_prev[1] = s->enc[1];
    ctx->est_ready = 1;
    return WIP_OK;
}

#if WIP_HAS_MOTORS
static casadi_real s_mp[WIP_N_MP];
static casadi_real s_duty;

/* out[i] = wip_motor_duty(tau[i], 2 pi d_i / (cpr dt), mp with V_bat = v_bat) */
static int motor_duties(const wip_ctx *ctx, const wip_real tau[2], int32_t dl, int32_t dr,
                        wip_real v_bat, wip_real out[2])
{
    const wip_config *cfg = &ctx->cfg;
    wip_real rate, den = cfg->sens[WIP_SENS_CPR] * cfg->dt, d[2];
    int i;
    d[0] = (wip_real)dl;
    d[1] = (wip_real)dr;
    WIP_MP_FILL(cfg, s_mp, v_bat);
    for (i = 0; i < 2; i++) {
        rate = TWO_PI * d[i] / den;
        s_arg[0] = &tau[i];
        s_arg[1] = &rate;
        s_arg[2] = s_mp;
        s_res[0] = &s_duty;
        if (MOTOR_DUTY(s_arg, s_res, s_iw, s_w, 0) != 0 || !isfinite(s_duty))
            return WIP_ERR_NUMERIC;
        out[i] = s_duty;
    }
    return WIP_OK;
}
#endif

int wip_step_sensors(wip_ctx *ctx, const wip_sensors *s, const wip_real ref[WIP_N_REF],
                     wip_real out[WIP_N_TAU])
{
    int i, st;
    int32_t dl = 0, dr = 0;
    wip_real tau[WIP_N_TAU];
    if (!ctx || !s || !ref || !out)
        return reject(ctx, out, WIP_ERR_NULL);
    if (ctx->magic != WIP_MAGIC)
        return reject(ctx, out, WIP_ERR_NOT_INIT);
    if (wip_config_check(&ctx->cfg, &ctx->bad_field) != WIP_OK)
        return reject(ctx, out, WIP_ERR_CONFIG);
    for (i = 0; i < WIP_N_REF; i++)
        if (!isfinite(ref[i]))
            return reject(ctx, out, WIP_ERR_REF_NONFINITE);
    for (i = 0; i < WIP_N_REF; i++)
        if (ABS(ref[i]) > ctx->cfg.input_limit)
            return reject(ctx, out, WIP_ERR_RANGE);
    st = sensor_checks(ctx, s, &dl, &dr);
    if (st == WIP_OK)
        st = estimate(ctx, s, dl, dr);
    if (st != WIP_OK) {
        ctx->u_prev[0] = ctx->u_prev[1] = WR(0.0);
        return reject(ctx, out, st);
    }
    st = control(ctx, ctx->y_hat, ref, tau);   /* rejects (tau = 0) itself */
    ctx->u_prev[0] = tau[0];
    ctx->u_prev[1] = tau[1];
    if (st != WIP_OK)
        return reject_quiet(ctx, out, st);
#if WIP_HAS_MOTORS
    st = motor_duties(ctx, tau, dl, dr, s->v_bat, out);
    if (st != WIP_OK) {
        ctx->n_steps--;                        /* control() counted the step as a success */
        return reject(ctx, out, st);
    }
#else
    out[0] = tau[0];
    out[1] = tau[1];
#endif
    return WIP_OK;
}

const wip_real *wip_estimate(const wip_ctx *ctx)
{
    if (!ctx || ctx->magic != WIP_MAGIC || !ctx->est_ready)
        return 0;
    return ctx->y_hat;
}

int wip_estimator_reset(wip_ctx *ctx, const wip_real pose[3])
{
    int i;
    if (!ctx)
        return WIP_ERR_NULL;
    if (ctx->magic != WIP_MAGIC)
        return WIP_ERR_NOT_INIT;
    if (pose)
        for (i = 0; i < 3; i++)
            if (!isfinite(pose[i]))
                return WIP_ERR_SENSOR_NONFINITE;
    estimator_clear(ctx);
    for (i = 0; i < 3; i++)
        ctx->pose0[i] = pose ? pose[i] : WR(0.0);
    return WIP_OK;
}
#endif

const char *wip_status_name(int status)
{
    switch (status) {
    case WIP_OK: return "WIP_OK";
    case WIP_ERR_NULL: return "WIP_ERR_NULL";
    case WIP_ERR_NOT_INIT: return "WIP_ERR_NOT_INIT";
    case WIP_ERR_Y_NONFINITE: return "WIP_ERR_Y_NONFINITE";
    case WIP_ERR_REF_NONFINITE: return "WIP_ERR_REF_NONFINITE";
    case WIP_ERR_RANGE: return "WIP_ERR_RANGE";
    case WIP_ERR_FALLEN: return "WIP_ERR_FALLEN";
    case WIP_ERR_NUMERIC: return "WIP_ERR_NUMERIC";
    case WIP_ERR_CONFIG: return "WIP_ERR_CONFIG";
    case WIP_ERR_ADAPTIVE_RESET: return "WIP_ERR_ADAPTIVE_RESET";
    case WIP_ERR_INIT_NUMERIC: return "WIP_ERR_INIT_NUMERIC";
    case WIP_ERR_SENSOR_NONFINITE: return "WIP_ERR_SENSOR_NONFINITE";
    case WIP_ERR_IMU_SATURATED: return "WIP_ERR_IMU_SATURATED";
    case WIP_ERR_IMU_DEAD: return "WIP_ERR_IMU_DEAD";
    case WIP_ERR_ENCODER_JUMP: return "WIP_ERR_ENCODER_JUMP";
    case WIP_ERR_VBAT: return "WIP_ERR_VBAT";
    default: return "WIP_ERR_UNKNOWN";
    }
}
