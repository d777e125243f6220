/* Cortex-M4F (QEMU mps2-an386) test of the firmware API:
 *   1. single controller steps vs host reference (double CasADi, wip_qemu_ref.h),
 *   2. closed loop wip_step + double RK4 plant for QREF_N_STEPS steps (2 s) vs
 *      wipcas.discrete.simulate_discrete at every QREF_EVERY-th step,
 *   3. bad input: NaN / inf / huge / fallen -> documented status, zero torque,
 *      adaptive state untouched,
 *   4. API contract: NULL before NOT_INIT, every rejection counted, config
 *      ranges (wip_init and re-checked by wip_step), adaptive-state recovery,
 *   5. instructions per call under -icount shift=0 (Cortex-M4F only; a count of 0
 *      or an implausible one is a failure).
 * Prints "N passed, M failed"; returns non-zero on failure. */
#include <stdint.h>
#include <string.h>
#include "semihost.h"
#include "icount.h"
#include "wip_firmware.h"
#include "plant_double.h"
#include "wip_scenario.h"
#include "wip_qemu_ref.h"
#if WIP_SINGLE
#include "wip_controller_step_f32.h"
#define CTRL_STEP wip_controller_step_f32
#define PREC "float"
/* tolerances: |got - want| <= TOL * (1 + |want|) */
#define TOL_TAU 1e-4
#define TOL_A   1e-5
#define TOL_X   1e-5
#else
#include "wip_controller_step.h"
#define CTRL_STEP wip_controller_step
#define PREC "double"
#define TOL_TAU 1e-9
#define TOL_A   1e-9
#define TOL_X   1e-9
#endif

static long passed, failed;
static wip_ctx ctx;

static double dabs(double v) { return v < 0.0 ? -v : v; }
#define ABSR(v) ((v) < (wip_real)0 ? -(v) : (v))

static void check(int ok, const char *what, long idx)
{
    if (ok) { passed++; return; }
    failed++;
    if (failed <= 20) {
        sh_puts("  FAIL "); sh_puts(what); sh_puts(" #"); sh_put_int(idx); sh_putc('\n');
    }
}

/* max over i of |got-want|/(1+|want|); NaN -> huge */
static double rel_err(const wip_real *got, const double *want, int n)
{
    double m = 0.0, e;
    int i;
    for (i = 0; i < n; i++) {
        e = dabs((double)got[i] - want[i]) / (1.0 + dabs(want[i]));
        if (!(e <= m)) m = (e == e) ? e : 1e300;
    }
    return m;
}

static void put_err(const char *what, double e)
{
    sh_puts(what); sh_put_float((float)e, 3); sh_putc('\n');
}

static void single_steps(void)
{
    wip_real y[WIP_N_STATE], ref[WIP_N_REF], tau[WIP_N_TAU];
    double et = 0.0, ea = 0.0, e;
    int c, i;
    for (c = 0; c < QREF_N_CASES; c++) {
        check(wip_init(&ctx, WIP_SCN_CONFIG) == WIP_OK, "wip_init", c);
        for (i = 0; i < WIP_N_STATE; i++) y[i] = (wip_real)qref_case_y[c][i];
        for (i = 0; i < WIP_N_REF; i++) ref[i] = (wip_real)qref_case_ref[c][i];
        for (i = 0; i < WIP_N_ADAPTIVE; i++) ctx.a[i] = (wip_real)qref_case_a[c][i];
        check(wip_step(&ctx, y, ref, tau) == WIP_OK, "single step status", c);
        e = rel_err(tau, qref_case_tau[c], WIP_N_TAU);
        check(e <= TOL_TAU, "single step tau", c);
        if (e > et) et = e;
        e = rel_err(ctx.a, qref_case_a_next[c], WIP_N_ADAPTIVE);
        check(e <= TOL_A, "single step a_next", c);
        if (e > ea) ea = e;
    }
    put_err("single steps: max |tau - ref|/(1+|ref|) = ", et);
    put_err("single steps: max |a_next - ref|/(1+|ref|) = ", ea);
}

/* generated wip_reference[_f32] (qemu_reference.c) */
void qemu_reference(double t, wip_real ref[WIP_N_REF]);

static void reference_at(long k, wip_real ref[WIP_N_REF])
{
    qemu_reference((double)k * WIP_SCN_DT, ref);
}

static void closed_loop(void)
{
    double x[7], xn[7], u[2], emax = 0.0, e;
    wip_real y[WIP_N_STATE], ref[WIP_N_REF], tau[WIP_N_TAU], xr[7];
    long k;
    int i, st;
    check(wip_init(&ctx, WIP_SCN_CONFIG) == WIP_OK, "wip_init", 0);
    memcpy(x, wip_scn_x0, sizeof x);
    for (k = 0; k <= QREF_N_STEPS; k++) {
        if (k % QREF_EVERY == 0) {
            for (i = 0; i < 7; i++) xr[i] = (wip_real)x[i];
            e = rel_err(xr, qref_x[k / QREF_EVERY], 7);
#if !WIP_SINGLE
            /* compare in double, not through wip_real */
            e = 0.0;
            for (i = 0; i < 7; i++) {
                double d = dabs(x[i] - qref_x[k / QREF_EVERY][i]) / (1.0 + dabs(qref_x[k / QREF_EVERY][i]));
                if (!(d <= e)) e = (d == d) ? d : 1e300;
            }
#endif
            check(e <= TOL_X, "closed-loop state", k);
            if (e > emax) emax = e;
        }
        if (k == QREF_N_STEPS) break;
        for (i = 0; i < WIP_N_STATE; i++) y[i] = (wip_real)x[i];
        reference_at(k, ref);
        st = wip_step(&ctx, y, ref, tau);
        if (st != WIP_OK) { check(0, "closed-loop wip_step status", k); return; }
        u[0] = (double)tau[0];
        u[1] = (double)tau[1];
        if (sim_plant_step(x, u, wip_scn_p, WIP_SCN_DT, xn) != 0) { check(0, "plant", k); return; }
        memcpy(x, xn, sizeof x);
    }
    sh_puts("closed loop: "); sh_put_int(QREF_N_STEPS); sh_puts(" steps ("); sh_put_fixed((float)(QREF_N_STEPS * WIP_SCN_DT), 1);
    sh_puts(" s), "); sh_put_int(QREF_N_CHECK); sh_puts(" checkpoints, max |x - host|/(1+|host|) = ");
    sh_put_float((float)emax, 3); sh_putc('\n');
}

static void bad_inputs(void)
{
    wip_real y[WIP_N_STATE], ref[WIP_N_REF], tau[WIP_N_TAU], a_before[WIP_N_ADAPTIVE];
    volatile wip_real zero = (wip_real)0;
    wip_real nan_v = zero / zero, inf_v = (wip_real)1 / zero;
    struct { int which, idx; wip_real v; int want; } cases[] = {
        {0, 0, 0, WIP_ERR_Y_NONFINITE}, {0, 3, 0, WIP_ERR_Y_NONFINITE},
        {0, 6, 0, WIP_ERR_Y_NONFINITE}, {1, 2, 0, WIP_ERR_REF_NONFINITE},
        {0, 0, (wip_real)1e30, WIP_ERR_RANGE}, {1, 0, (wip_real)-1e30, WIP_ERR_RANGE},
        {0, 3, (wip_real)2.0, WIP_ERR_FALLEN}, {0, 3, (wip_real)-1.6, WIP_ERR_FALLEN},
    };
    int n = (int)(sizeof cases / sizeof cases[0]), c, i, k;
    cases[0].v = nan_v; cases[1].v = inf_v; cases[2].v = -inf_v; cases[3].v = nan_v;
    check(wip_init(&ctx, WIP_SCN_CONFIG) == WIP_OK, "wip_init", 0);
    for (c = 0; c < n; c++) {
        for (i = 0; i < WIP_N_STATE; i++) y[i] = (wip_real)qref_case_y[1][i];
        for (i = 0; i < WIP_N_REF; i++) ref[i] = (wip_real)qref_case_ref[1][i];
        if (cases[c].which == 0) y[cases[c].idx] = cases[c].v; else ref[cases[c].idx] = cases[c].v;
        memcpy(a_before, ctx.a, sizeof a_before);
        tau[0] = tau[1] = (wip_real)123;
        k = wip_step(&ctx, y, ref, tau);
        check(k == cases[c].want, "bad input status", c);
        check(tau[0] == (wip_real)0 && tau[1] == (wip_real)0, "bad input zero tau", c);
        check(memcmp(a_before, ctx.a, sizeof a_before) == 0, "bad input a unchanged", c);
    }
    check(wip_step(0, y, ref, tau) == WIP_ERR_NULL, "NULL ctx", 0);
    sh_puts("bad inputs: "); sh_put_int(n); sh_puts(" cases checked\n");
}

#if WIP_SINGLE
#define DENORMAL ((wip_real)1e-40f)
#else
#define DENORMAL ((wip_real)1e-310)
#endif

static wip_ctx s_zero_ctx;   /* static storage: zeroed, never initialised */

static void api_contract(void)
{
    wip_real y[WIP_N_STATE], ref[WIP_N_REF], tau[WIP_N_TAU], a0[WIP_N_ADAPTIVE];
    volatile wip_real zero = (wip_real)0;
    wip_real nan_v = zero / zero, inf_v = (wip_real)1 / zero;
    wip_config cfg;
    unsigned long n0;
    int i, st, n = 0, k;
    struct { int field; wip_real v; } bad[] = {
        {WIP_FIELD_DT, (wip_real)1e30}, {WIP_FIELD_DT, DENORMAL}, {WIP_FIELD_DT, (wip_real)0},
        {WIP_FIELD_DT, (wip_real)-1e-3}, {WIP_FIELD_DT, 0}, {WIP_FIELD_TAU_MAX, DENORMAL},
        {WIP_FIELD_TAU_MAX, (wip_real)-5}, {WIP_FIELD_TAU_MAX, 0}, {WIP_FIELD_TAU_MAX, (wip_real)1e5},
        {WIP_FIELD_FALL_LIMIT, (wip_real)100}, {WIP_FIELD_FALL_LIMIT, (wip_real)1.6},
        {WIP_FIELD_INPUT_LIMIT, 0}, {WIP_FIELD_INPUT_LIMIT, (wip_real)1e30},
        {WIP_FIELD_C + 0, 0}, {WIP_FIELD_C + 0, (wip_real)-8}, {WIP_FIELD_C + 3, DENORMAL},
        {WIP_FIELD_C + 6, (wip_real)1e30}, {WIP_FIELD_C + WIP_N_PARAM, 0},
        {WIP_FIELD_C + WIP_N_C - 1, (wip_real)-0.1}, {WIP_FIELD_C + WIP_N_C - 1, (wip_real)0},
    };
    bad[4].v = nan_v; bad[7].v = inf_v; bad[11].v = nan_v; bad[13].v = nan_v; bad[17].v = inf_v;
    for (i = 0; i < WIP_N_STATE; i++) y[i] = (wip_real)qref_case_y[1][i];
    for (i = 0; i < WIP_N_REF; i++) ref[i] = (wip_real)qref_case_ref[1][i];

    /* NULL comes before NOT_INIT; both count in the (zeroed) ctx */
    check(wip_step(&s_zero_ctx, 0, ref, tau) == WIP_ERR_NULL, "NULL y on uninitialised ctx", 0);
    check(wip_step(&s_zero_ctx, y, ref, 0) == WIP_ERR_NULL, "NULL tau on uninitialised ctx", 0);
    check(wip_step(&s_zero_ctx, y, ref, tau) == WIP_ERR_NOT_INIT, "NOT_INIT", 0);
    check(s_zero_ctx.n_rejected == 3ul && s_zero_ctx.last_status == WIP_ERR_NOT_INIT,
          "NULL/NOT_INIT counted in n_rejected", 0);
    n0 = wip_n_rejected_null_ctx();
    check(wip_step(0, y, ref, tau) == WIP_ERR_NULL && wip_n_rejected_null_ctx() == n0 + 1ul,
          "NULL ctx counted in wip_n_rejected_null_ctx", 0);
    n += 5;

    /* wip_init: NULL cfg; every out-of-range value refused, with its field named */
    check(wip_init(&ctx, 0) == WIP_ERR_NULL, "wip_init NULL cfg", 0);
    check(strcmp(wip_config_field_name(WIP_FIELD_C), "nominal.m_p") == 0
          && strcmp(wip_config_field_name(WIP_FIELD_TAU_MAX), "tau_max") == 0
          && strcmp(wip_config_field_name(WIP_N_CONFIG_FIELDS), "unknown") == 0, "field names", 0);
    n += 2;
    for (k = 0; k < (int)(sizeof bad / sizeof bad[0]); k++) {
        cfg = *WIP_SCN_CONFIG;
        if (bad[k].field == WIP_FIELD_DT) cfg.dt = bad[k].v;
        else if (bad[k].field == WIP_FIELD_TAU_MAX) cfg.tau_max = bad[k].v;
        else if (bad[k].field == WIP_FIELD_FALL_LIMIT) cfg.fall_limit = bad[k].v;
        else if (bad[k].field == WIP_FIELD_INPUT_LIMIT) cfg.input_limit = bad[k].v;
        else cfg.c[bad[k].field - WIP_FIELD_C] = bad[k].v;
        st = wip_init(&ctx, &cfg);
        check(st == WIP_ERR_CONFIG && ctx.bad_field == bad[k].field, "wip_init bad config", k);
        check(wip_step(&ctx, y, ref, tau) == WIP_ERR_NOT_INIT && ctx.n_rejected == 1ul,
              "step after failed init", k);
        n++;
    }
    cfg = *WIP_SCN_CONFIG;
    cfg.dt = (wip_real)WIP_DT_MIN; cfg.tau_max = (wip_real)WIP_TAU_MAX_MAX;
    cfg.fall_limit = (wip_real)WIP_FALL_LIMIT_MAX; cfg.input_limit = (wip_real)WIP_INPUT_LIMIT_MIN * 100;
    check(wip_init(&ctx, &cfg) == WIP_OK && ctx.bad_field == WIP_FIELD_NONE, "bounds accepted", 0);
    n++;

    /* wip_step re-validates ctx.cfg: a corrupted value is refused, never used */
    check(wip_init(&ctx, WIP_SCN_CONFIG) == WIP_OK, "wip_init", 0);
    memcpy(a0, ctx.a, sizeof a0);
    ctx.cfg.tau_max = nan_v;
    tau[0] = tau[1] = (wip_real)123;
    check(wip_step(&ctx, y, ref, tau) == WIP_ERR_CONFIG && ctx.bad_field == WIP_FIELD_TAU_MAX
          && tau[0] == (wip_real)0 && tau[1] == (wip_real)0, "NaN tau_max after init", 0);
    ctx.cfg.tau_max = (wip_real)-5;
    check(wip_step(&ctx, y, ref, tau) == WIP_ERR_CONFIG && tau[0] == (wip_real)0, "negative tau_max after init", 0);
    ctx.cfg.tau_max = WIP_SCN_CONFIG->tau_max;
    ctx.cfg.dt = (wip_real)1e30;
    check(wip_step(&ctx, y, ref, tau) == WIP_ERR_CONFIG && ctx.bad_field == WIP_FIELD_DT, "huge dt after init", 0);
    check(memcmp(a0, ctx.a, sizeof a0) == 0 && ctx.n_rejected == 3ul, "refused steps counted, a untouched", 0);
    n += 1;
    ctx.cfg.dt = WIP_SCN_CONFIG->dt;
    ctx.cfg.c[WIP_N_PARAM + 1] = -ctx.cfg.c[WIP_N_PARAM + 1];   /* gain k1 < 0 */
    check(wip_step(&ctx, y, ref, tau) == WIP_ERR_CONFIG && ctx.bad_field == WIP_FIELD_C + WIP_N_PARAM + 1
          && strcmp(wip_config_field_name(ctx.bad_field), "k1") == 0, "negative gain after init", 0);
    ctx.cfg.c[WIP_N_PARAM + 1] = WIP_SCN_CONFIG->c[WIP_N_PARAM + 1];
    ctx.cfg.tau_max = (wip_real)1;   /* valid change: used, |tau| <= 1 */
    check(wip_step(&ctx, y, ref, tau) == WIP_OK && ABSR(tau[0]) <= (wip_real)1 && ABSR(tau[1]) <= (wip_real)1,
          "valid cfg change used", 0);
    n += 5;

    /* a NaN in the adaptive state: one WIP_ERR_ADAPTIVE_RESET, a = a0, then normal steps */
    check(wip_init(&ctx, WIP_SCN_CONFIG) == WIP_OK, "wip_init", 0);
    ctx.a[5] = nan_v;
    check(wip_step(&ctx, y, ref, tau) == WIP_ERR_ADAPTIVE_RESET && tau[0] == (wip_real)0
          && ctx.n_adaptive_resets == 1ul && ctx.n_rejected == 1ul, "NaN in a: reset", 0);
    check(memcmp(a0, ctx.a, sizeof a0) == 0, "NaN in a: a = wip_controller_init()", 0);
    check(wip_step(&ctx, y, ref, tau) == WIP_OK && tau[0] == tau[0] && tau[0] != (wip_real)0,
          "NaN in a: next step ok", 0);
    ctx.a[0] = inf_v;
    check(wip_reset_adaptive(&ctx) == WIP_OK && ctx.n_adaptive_resets == 2ul
          && memcmp(a0, ctx.a, sizeof a0) == 0, "wip_reset_adaptive", 0);
    check(wip_reset_adaptive(&s_zero_ctx) == WIP_ERR_NOT_INIT && wip_reset_adaptive(0) == WIP_ERR_NULL,
          "wip_reset_adaptive on bad ctx", 0);
    n += 5;
    sh_puts("api contract: "); sh_put_int(n); sh_puts(" cases checked\n");
}

/* ---- timing ---- */
static const casadi_real *t_arg[5];
static casadi_real *t_res[2];
static casadi_real t_tau[2], t_a[WIP_N_ADAPTIVE], t_y[7], t_ref[7], t_dt;
typedef int (*cfn)(const casadi_real **, casadi_real **, casadi_int *, casadi_real *, int);
static int noop(const casadi_real **a, casadi_real **r, casadi_int *i, casadi_real *w, int m)
{ (void)a; (void)r; (void)i; (void)w; (void)m; return 0; }
static cfn volatile t_fn;
typedef int (*sfn)(wip_ctx *, const wip_real *, const wip_real *, wip_real *);
static int noop_step(wip_ctx *c, const wip_real *y, const wip_real *r, wip_real *t)
{ (void)c; (void)y; (void)r; (void)t; return 0; }
static sfn volatile t_step;
typedef int (*pfn)(const double *, const double *, const double *, double, double *);
static int noop_plant(const double *x, const double *u, const double *p, double dt, double *xn)
{ (void)x; (void)u; (void)p; (void)dt; (void)xn; return 0; }
static pfn volatile t_plant;
#define NT 64

static uint32_t loop_ctrl(cfn f)
{
    uint32_t t0, t1; int r;
    t_fn = f;
    t0 = icount_now();
    for (r = 0; r < NT; r++) (void)t_fn(t_arg, t_res, 0, 0, 0);
    t1 = icount_now();
    return icount_ticks(t0, t1);
}
static uint32_t loop_step(sfn f, const wip_real *y, const wip_real *ref, wip_real *tau)
{
    uint32_t t0, t1; int r;
    t_step = f;
    t0 = icount_now();
    for (r = 0; r < NT; r++) { ctx.a[0] = t_a[0]; (void)t_step(&ctx, y, ref, tau); }
    t1 = icount_now();
    return icount_ticks(t0, t1);
}
static uint32_t loop_plant(pfn f, double *x, double *u, double *xn)
{
    uint32_t t0, t1; int r;
    t_plant = f;
    t0 = icount_now();
    for (r = 0; r < NT; r++) (void)t_plant(x, u, wip_scn_p, WIP_SCN_DT, xn);
    t1 = icount_now();
    return icount_ticks(t0, t1);
}

/* Plausible instructions per SysTick tick and per call: -icount shift=0 on mps2-an386 gives
 * exactly 40 per tick (1 ns per instruction, 25 MHz SysTick), the same in every calibration;
 * 0 means SysTick did not count, a ratio that changes between two calibrations that it
 * counted wall-clock time (QEMU without -icount).  embedded/check_instr.py checks the printed
 * lines again, with the budgets. */
#define IPT_MIN 1.0f
#define IPT_MAX 1000.0f
#define INSTR_MAX 1e7f

/* One INSTR line: instructions per call, the no-op loop's subtracted; under QEMU a count
 * that is not > 0 and plausible is a failure.  On the host nothing is printed (the stand-in
 * SysTick reads 0) but the loops still run (sanitizers, valgrind). */
static void report(const char *name, uint32_t fn, uint32_t nop, float ipt)
{
#ifdef __arm__
    float n = (float)((long)fn - (long)nop) * ipt / (float)NT;
    sh_puts("INSTR "); sh_puts(name); sh_puts(" ("); sh_puts(PREC); sh_puts("): ");
    sh_put_fixed(n, 0);
    sh_puts(" instructions/call\n");
    check(n >= 1.0f && n < INSTR_MAX, "instruction count > 0 and plausible", 0);
#else
    (void)name; (void)fn; (void)nop; (void)ipt;
#endif
}

static void timing(void)
{
    float ipt, ipt2;
    int i;
    double x[7], u[2], xn[7];
    wip_real tau[2];
    const int c = 3;
    for (i = 0; i < 7; i++) { t_y[i] = (casadi_real)qref_case_y[c][i]; t_ref[i] = (casadi_real)qref_case_ref[c][i]; x[i] = qref_case_y[c][i]; }
    for (i = 0; i < WIP_N_ADAPTIVE; i++) t_a[i] = (casadi_real)qref_case_a[c][i];
    u[0] = qref_case_tau[c][0]; u[1] = qref_case_tau[c][1];
    t_dt = (casadi_real)WIP_SCN_DT;
    t_arg[0] = t_y; t_arg[1] = t_ref; t_arg[2] = t_a; t_arg[3] = &t_dt; t_arg[4] = WIP_SCN_CONFIG->c;
    t_res[0] = t_tau; t_res[1] = ctx.a;   /* a_next must not alias a */
    (void)wip_init(&ctx, WIP_SCN_CONFIG);
    icount_init();
    ipt = icount_calibrate();
    ipt2 = icount_calibrate();
#ifdef __arm__
    sh_puts("icount: "); sh_put_fixed(ipt, 3); sh_puts(" instructions per SysTick tick\n");
    /* counted instructions repeat exactly; wall-clock time (QEMU without -icount) does not */
    check(ipt >= IPT_MIN && ipt <= IPT_MAX && ipt2 - ipt <= 1e-3f * ipt && ipt - ipt2 <= 1e-3f * ipt,
          "SysTick counts instructions, repeatably (run QEMU with -icount shift=0)", 0);
#else
    (void)ipt2;
    sh_puts("instruction counts: not measured on the host (only on the Cortex-M4F under QEMU -icount)\n");
#endif
    report("wip_controller_step", loop_ctrl(CTRL_STEP), loop_ctrl(noop), ipt);
    report("wip_step (checks + controller + saturation)", loop_step(wip_step, t_y, t_ref, tau),
           loop_step(noop_step, t_y, t_ref, tau), ipt);
    report("plant RK4 step, double (test harness only)", loop_plant(sim_plant_step, x, u, xn),
           loop_plant(noop_plant, x, u, xn), ipt);
}

int main(void)
{
#ifdef __arm__
    sh_puts("wip firmware test on mps2-an386 (Cortex-M4F), ");
#else
    sh_puts("wip firmware test on the host (instruction counts only under QEMU), ");
#endif
    sh_puts(PREC); sh_putc('\n');
    single_steps();
    closed_loop();
    bad_inputs();
    api_contract();
    timing();
    sh_put_int(passed); sh_puts(" passed, "); sh_put_int(failed); sh_puts(" failed\n");
    return failed ? 1 : 0;
}
