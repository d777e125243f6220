/* Double-precision plant for the host/QEMU closed loops: wraps the generated
 * wip_plant_step (RK4 of wip_plant) in its own translation unit, so that it can
 * be linked next to the float controller (each CasADi header defines casadi_real). */
#ifndef PLANT_DOUBLE_H
#define PLANT_DOUBLE_H
int sim_plant_step(const double x[7], const double u[2], const double p[10], double dt,
                   double x_next[7]);
#endif
