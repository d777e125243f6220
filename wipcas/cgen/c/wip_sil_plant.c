/* wip_sil_plant.c: the double RK4 plant step of the software-in-the-loop driver
 * (wip_sil.c), in its own translation unit: the generated headers define casadi_real
 * (double here, float in wip_reference_f32.h), so the two must not meet in one file. */
#include "wip_plant_step.h"

int wip_sil_plant(const double x[7], const double u[2], const double p[10], double dt,
                  double x_next[7]);

/* one RK4 step of the plant, torque u held (double) */
int wip_sil_plant(const double x[7], const double u[2], const double p[10], double dt,
                  double x_next[7])
{
    const double *arg[wip_plant_step_SZ_ARG];
    double *res[wip_plant_step_SZ_RES];
    double w[wip_plant_step_SZ_W + 1];
    arg[0] = x;
    arg[1] = u;
    arg[2] = p;
    arg[3] = &dt;
    res[0] = x_next;
    return wip_plant_step(arg, res, 0, w, 0);
}
