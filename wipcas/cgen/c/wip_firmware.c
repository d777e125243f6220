/* wip_firmware.c: see wip_firmware.h. */
#include "wip_firmware.h"

#include <math.h>   /* isfinite (a macro: no libm call) */

#if WIP_SINGLE
#include "wip_controller_step_f32.h"
#define CTRL_STEP  wip_controller_step_f32
#define CTRL_INIT  wip_controller_init_f32
#define CTRL_SZ(n) wip_controller_step_f32_SZ_##n
#define INIT_SZ(n) wip_controller_init_f32_SZ_##n
#define WR(x) x##f
#else
#include "wip_controller_step.h"
#define CTRL_STEP  wip_controller_step
#define CTRL_INIT  wip_controller_init
#define CTRL_SZ(n) wip_controller_step_SZ_##n
#define INIT_SZ(n) wip_controller_init_SZ_##n
#define WR(x) x
#endif

#define WIP_MAGIC 0x57495031u  /* "WIP1" */
#define MAX2(a, b) ((a) > (b) ? (a) : (b))
#define SZ1(x) MAX2((x), 1)    /* no zero-length arrays */
#define ABS(x) ((x) < 0 ? -(x) : (x))

/* CasADi work arrays, sized from the generated *_SZ_* macros (static, not reentrant). */
static const casadi_real *s_arg[SZ1(MAX2(CTRL_SZ(ARG), INIT_SZ(ARG)))];
static casadi_real *s_res[SZ1(MAX2(CTRL_SZ(RES), INIT_SZ(RES)))];
static casadi_int s_iw[SZ1(MAX2(CTRL_SZ(IW), INIT_SZ(IW)))];
static casadi_real s_w[SZ1(MAX2(CTRL_SZ(W), INIT_SZ(W)))];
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
typedef char wip_config_fields_match[(WIP_N_CONFIG_FIELDS == WIP_FIELD_C + WIP_N_C) ? 1 : -1];

static wip_real field_value(const wip_config *cfg, int i)
{
    switch (i) {
    case WIP_FIELD_DT: return cfg->dt;
    case WIP_FIELD_TAU_MAX: return cfg->tau_max;
    case WIP_FIELD_FALL_LIMIT: return cfg->fall_limit;
    case WIP_FIELD_INPUT_LIMIT: return cfg->input_limit;
    default: return cfg->c[i - WIP_FIELD_C];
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
}

int wip_init(wip_ctx *ctx, const wip_config *cfg)
{
    int st;
    if (!ctx)
        return WIP_ERR_NULL;
    ctx->magic = 0u;
    ctx->n_steps = ctx->n_saturated = ctx->n_rejected = ctx->n_adaptive_resets = 0ul;
    ctx->bad_field = WIP_FIELD_NONE;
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

int wip_step(wip_ctx *ctx, const wip_real y[WIP_N_STATE], const wip_real ref[WIP_N_REF],
             wip_real tau[WIP_N_TAU])
{
    int i, sat = 0;
    wip_real lim;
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
    lim = ctx->cfg.input_limit;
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
    default: return "WIP_ERR_UNKNOWN";
    }
}
