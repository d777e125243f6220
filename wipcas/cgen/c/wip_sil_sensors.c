/* wip_sil_sensors.c: the double plant of the sensor loop of the software-in-the-loop driver
 * (wip_sil.c, issue 16): wip_sensor_plant[_motor][_body] (rates, tau, current), its RK4 step
 * and wip_imu, in their own translation unit (double casadi_real; the firmware's may be
 * float).  wip_sil_sensor_names.h (written by wipcas.cgen.sil) names the generated functions
 * of the kit's true actuation and motors; without [sensors] this file defines nothing. */
#include "wip_controller_dims.h"
#if WIP_HAS_SENSORS
#include "wip_sil_sensor_names.h"
#include "wip_sensor_plant.h"
#include "wip_imu.h"

#include "wip_sil_sensors.h"

#define MAXW(a, b) ((a) > (b) ? (a) : (b))
static double s_w[MAXW(MAXW(SIL_RATES_SZ_W, SIL_STEP_SZ_W), wip_imu_SZ_W) + 1];
static casadi_int s_iw[MAXW(MAXW(SIL_RATES_SZ_IW, SIL_STEP_SZ_IW), wip_imu_SZ_IW) + 1];

int wip_sil_sensor_rates(const double xa[9], const double u[2], const double p[10],
                         const double mp[9], double xa_dot[9], double tau[2], double cur[2])
{
    const double *arg[MAXW(SIL_RATES_SZ_ARG, 4)];
    double *res[MAXW(SIL_RATES_SZ_RES, 3)];
    arg[0] = xa;
    arg[1] = u;
    arg[2] = p;
    arg[3] = mp;
    res[0] = xa_dot;
    res[1] = tau;
    res[2] = cur;
    return SIL_RATES(arg, res, s_iw, s_w, 0);
}

int wip_sil_sensor_step(const double xa[9], const double u[2], const double p[10],
                        const double mp[9], double dt, double xa_next[9])
{
    const double *arg[MAXW(SIL_STEP_SZ_ARG, 5)];
    double *res[MAXW(SIL_STEP_SZ_RES, 1)];
    arg[0] = xa;
    arg[1] = u;
    arg[2] = p;
    arg[3] = mp;
    arg[4] = &dt;
    res[0] = xa_next;
    return SIL_STEP(arg, res, s_iw, s_w, 0);
}

int wip_sil_imu(const double x[7], const double xdot[7], const double p[10], double h,
                double gyro[3], double accel[3])
{
    const double *arg[MAXW(wip_imu_SZ_ARG, 4)];
    double *res[MAXW(wip_imu_SZ_RES, 2)];
    arg[0] = x;
    arg[1] = xdot;
    arg[2] = p;
    arg[3] = &h;
    res[0] = gyro;
    res[1] = accel;
    return wip_imu(arg, res, s_iw, s_w, 0);
}
#else
typedef int wip_sil_sensors_empty;   /* ISO C: a translation unit is not empty */
#endif
