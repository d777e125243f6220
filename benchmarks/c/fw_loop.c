/* Timed host closed loop with the embedded firmware API: the loop of
 * embedded/host/wip_sim.c (cfg = *WIP_SCN_CONFIG from `wipcas codegen`,
 * wip_init / wip_step at 1/cfg.dt, reference from the generated wip_reference[_f32]
 * via embedded/qemu/qemu_reference.c,
 * double RK4 plant sim_plant_step, ZOH torque) without any I/O inside the loop,
 * timed with CLOCK_MONOTONIC.  Each repeat times wip_init and the whole loop.
 * Usage: fw_loop N_REPEATS [T_END]
 * Prints "loop_ms <x>" per repeat, then
 * "final theta <theta> status <name> steps <k> dt <dt> saturated <n>" (last repeat). */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "wip_firmware.h"
#include "plant_double.h"
#include "wip_scenario.h"

/* wip_reference[_f32] at t (embedded/qemu/qemu_reference.c, its own translation unit) */
void qemu_reference(double t, wip_real ref[WIP_N_REF]);

static double now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return 1e9 * (double)ts.tv_sec + (double)ts.tv_nsec;
}

int main(int argc, char **argv)
{
    long n_rep = argc > 1 ? atol(argv[1]) : 5;
    double t_end = argc > 2 ? atof(argv[2]) : WIP_SCN_T_END, dt, x[7], xn[7], u[2];
    wip_config cfg;
    wip_ctx ctx;
    wip_real y[WIP_N_STATE], ref[WIP_N_REF], tau[WIP_N_TAU];
    long k = 0, n, r;
    int i, st = WIP_OK;

    cfg = *WIP_SCN_CONFIG;
    dt = (double)cfg.dt;
    n = (long)(t_end / dt + 0.5);
    for (r = 0; r < n_rep; ++r) {
        double t0 = now_ns(), t1;
        if (wip_init(&ctx, &cfg) != WIP_OK) {
            fprintf(stderr, "wip_init: %s (field %s)\n", wip_status_name(ctx.last_status),
                    wip_config_field_name(ctx.bad_field));
            return 1;
        }
        st = WIP_OK;
        memcpy(x, wip_scn_x0, sizeof x);
        for (k = 0; k < n; k++) {
            double t = (double)k * dt;
            for (i = 0; i < WIP_N_STATE; i++) y[i] = (wip_real)x[i];
            qemu_reference(t, ref);
            st = wip_step(&ctx, y, ref, tau);
            if (st != WIP_OK) break;
            u[0] = (double)tau[0];
            u[1] = (double)tau[1];
            if (sim_plant_step(x, u, wip_scn_p, dt, xn) != 0) { st = -1; break; }
            memcpy(x, xn, sizeof x);
        }
        t1 = now_ns();
        printf("loop_ms %.6f\n", (t1 - t0) * 1e-6);
        if (st != WIP_OK) break;
    }
    printf("final theta %.17g status %s steps %ld dt %.17g saturated %lu\n", x[3],
           st == -1 ? "plant_failed" : wip_status_name(st), k, dt, ctx.n_saturated);
    return st == WIP_OK ? 0 : 1;
}
