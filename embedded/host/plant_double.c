#include "plant_double.h"
#include "wip_plant_step.h"

int sim_plant_step(const double x[7], const double u[2], const double p[10], double dt,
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
