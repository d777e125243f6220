/* Timed host closed loop with the embedded firmware API: the loop of
 * embedded/host/wip_sim.c (wip_init / wip_step at 1 kHz, reference from the
 * generated wip_reference, double RK4 plant sim_plant_step, ZOH torque) without
 * any I/O inside the loop, timed with CLOCK_MONOTONIC.
 * Usage: fw_loop N_REPEATS [T_END]
 * Prints "loop_ms <x>" per repeat, then "final theta <theta> status <name>". */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "wip_firmware.h"
#include "plant_double.h"
#include "wip_scenario.h"
#include "wip_reference.h"

static double now_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return 1e9 * (double)ts.tv_sec + (double)ts.tv_nsec;
}

int main(int argc, char **argv) {
    long n_rep = argc > 1 ? atol(argv[1]) : 5;
    double t_end = argc > 2 ? atof(argv[2]) : WIP_SCN_T_END, dt = WIP_SCN_DT;
    double x[7], xn[7], u[2];
    wip_config cfg;
    wip_ctx ctx;
    wip_real y[WIP_N_STATE], ref[WIP_N_REF], tau[WIP_N_TAU];
    int st = WIP_OK;
    long n = (long)(t_end / dt + 0.5);
    for (long r = 0; r < n_rep; ++r) {
        double t0 = now_ns();
        wip_default_config(&cfg);
        cfg.dt = (wip_real)dt;
        if (wip_init(&ctx, &cfg) != WIP_OK) { fprintf(stderr, "wip_init failed\n"); return 1; }
        memcpy(x, wip_scn_x0, sizeof x);
        for (long k = 0; k < n; ++k) {
            casadi_real tt = (casadi_real)((double)k * dt);
            const casadi_real *arg[1] = {&tt};
            casadi_real *res[1] = {ref};
            (void)wip_reference(arg, res, 0, 0, 0);
            for (int i = 0; i < WIP_N_STATE; i++) y[i] = (wip_real)x[i];
            st = wip_step(&ctx, y, ref, tau);
            if (st != WIP_OK) break;
            u[0] = (double)tau[0];
            u[1] = (double)tau[1];
            if (sim_plant_step(x, u, wip_scn_p, dt, xn) != 0) { st = -1; break; }
            memcpy(x, xn, sizeof x);
        }
        double t1 = now_ns();
        printf("loop_ms %.6f\n", (t1 - t0) * 1e-6);
    }
    printf("final theta %.17g status %s\n", x[3], st == -1 ? "plant_failed" : wip_status_name(st));
    return st == WIP_OK ? 0 : 1;
}
