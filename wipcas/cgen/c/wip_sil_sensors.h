/* wip_sil_sensors.h: the double plant of the SIL sensor loop (wip_sil_sensors.c), called by
 * wip_sil.c.  Hand-written (wipcas/cgen/c/); only with WIP_HAS_SENSORS.
 *   wip_sil_sensor_rates(xa[9], u[2], p[10], mp[9]) -> xa_dot[9], tau[2], cur[2]
 *   wip_sil_sensor_step(xa[9], u[2], p[10], mp[9], dt) -> xa_next[9]   (RK4)
 *   wip_sil_imu(x[7], xdot[7], p[10], h) -> gyro[3], accel[3]
 * Each returns the generated function's status (0: OK). */
#ifndef WIP_SIL_SENSORS_H
#define WIP_SIL_SENSORS_H
int wip_sil_sensor_rates(const double xa[9], const double u[2], const double p[10],
                         const double mp[9], double xa_dot[9], double tau[2], double cur[2]);
int wip_sil_sensor_step(const double xa[9], const double u[2], const double p[10],
                        const double mp[9], double dt, double xa_next[9]);
int wip_sil_imu(const double x[7], const double xdot[7], const double p[10], double h,
                double gyro[3], double accel[3]);
#endif
