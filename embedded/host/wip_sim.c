/* Host closed loop: the scenario of build/gen/wip_scenario.h (its wip_config_<name>
 * from `wipcas codegen`, t_end, initial state, true vehicle) with the firmware API
 * (wip_init / wip_step, float or double by WIP_SINGLE), the reference from the
 * generated wip_reference[_f32] and the double RK4 plant wip_plant_step (ZOH torque).
 *
 *   wip_sim [-o out.csv] [-t T_END] [-s TAU_MAX]
 *
 * CSV rows k = 0..N: k, t, x[7] at t_k, tau[2] applied over [t_k, t_k+1)
 * (zero in the last row), status.  Exit status 0, or 1 if wip_step failed. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "wip_firmware.h"
#include "plant_double.h"
#include "wip_scenario.h"
#if WIP_SINGLE
#include "wip_reference_f32.h"
#define REF_FN wip_reference_f32
#else
#include "wip_reference.h"
#define REF_FN wip_reference
#endif

static void reference(double t, wip_real ref[WIP_N_REF])
{
    const casadi_real *arg[1];
    casadi_real *res[1];
    casadi_real tt = (casadi_real)t;
    arg[0] = &tt;
    res[0] = ref;
    (void)REF_FN(arg, res, 0, 0, 0);
}

int main(int argc, char **argv)
{
    const char *path = "wip_sim.csv";
    double t_end = WIP_SCN_T_END, dt = WIP_SCN_DT, x[7], xn[7], u[2];
    wip_config cfg;
    wip_ctx ctx;
    wip_real y[WIP_N_STATE], ref[WIP_N_REF], tau[WIP_N_TAU];
    long k, n;
    int i, st = WIP_OK;
    FILE *f;

    cfg = *WIP_SCN_CONFIG;
    for (i = 1; i + 1 < argc; i += 2) {
        if (!strcmp(argv[i], "-o")) path = argv[i + 1];
        else if (!strcmp(argv[i], "-t")) t_end = atof(argv[i + 1]);
        else if (!strcmp(argv[i], "-s")) cfg.tau_max = (wip_real)atof(argv[i + 1]);
        else { fprintf(stderr, "usage: %s [-o out.csv] [-t T_END] [-s TAU_MAX]\n", argv[0]); return 2; }
    }
    dt = (double)cfg.dt;
    if (wip_init(&ctx, &cfg) != WIP_OK) {
        fprintf(stderr, "wip_init: %s (field %s)\n", wip_status_name(ctx.last_status),
                wip_config_field_name(ctx.bad_field));
        return 1;
    }
    f = fopen(path, "w");
    if (!f) { perror(path); return 2; }
    fprintf(f, "k,t,x,y,phi,theta,v,omega,theta_dot,tau_l,tau_r,status\n");
    memcpy(x, wip_scn_x0, sizeof x);
    n = (long)(t_end / dt + 0.5);
    for (k = 0; k <= n; k++) {
        double t = (double)k * dt;
        tau[0] = tau[1] = (wip_real)0;
        if (k < n) {
            for (i = 0; i < WIP_N_STATE; i++) y[i] = (wip_real)x[i];
            reference(t, ref);
            st = wip_step(&ctx, y, ref, tau);
        }
        fprintf(f, "%ld,%.17g", k, t);
        for (i = 0; i < 7; i++) fprintf(f, ",%.17g", x[i]);
        fprintf(f, ",%.17g,%.17g,%d\n", (double)tau[0], (double)tau[1], st);
        if (st != WIP_OK) {
            fprintf(stderr, "wip_step at k = %ld: %s\n", k, wip_status_name(st));
            break;
        }
        if (k < n) {
            u[0] = (double)tau[0];
            u[1] = (double)tau[1];
            if (sim_plant_step(x, u, wip_scn_p, dt, xn) != 0) { st = -1; break; }
            memcpy(x, xn, sizeof x);
        }
    }
    fclose(f);
    printf("wip_sim %s (%s): %ld steps of %g s, %lu saturated, final x = %.6f y = %.6f theta = %.3g, status %s\n",
           WIP_SCN_NAME, WIP_SINGLE ? "float" : "double", k < n ? k : n, dt, ctx.n_saturated, x[0], x[1], x[3],
           wip_status_name(st));
    return st == WIP_OK ? 0 : 1;
}
