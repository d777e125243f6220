/* wip_firmware: 1 kHz corrected adaptive fuzzy controller of the WIP vehicle
 * (Yue et al. 2015), wrapping the CasADi-generated wip_controller_step[_f32].
 * Hand-written (wipcas/cgen/c/); `wipcas codegen` copies it next to the generated C.
 *
 * Precision: compile everything with -DWIP_SINGLE=1 (default; float, uses
 * wip_controller_step_f32.c) or -DWIP_SINGLE=0 (double, uses
 * wip_controller_step.c).  wip_real is the matching type.
 *
 * Orders and units (SI):
 *   y[7]   = [x, y, phi, theta, v, omega, theta_dot]    m, m, rad, rad, m/s, rad/s, rad/s
 *   ref[7] = [x_d, y_d, phi_d, v_d, omega_d, v_d_dot, omega_d_dot]
 *                                                       m, m, rad, m/s, rad/s, m/s^2, rad/s^2
 *   tau[2] = [tau_l, tau_r]                             N*m (left, right wheel)
 * The vehicle is configured at run time: wip_config holds the nominal parameters
 * and the gains (c, the order of wip_controller_dims.h), the sample time and the
 * limits.  `wipcas codegen --config FILE --out DIR` writes a validated one as
 * wip_config_<name>.c.  One firmware image serves any vehicle.
 *
 * Memory: no heap, no stdio.  All state lives in the caller's wip_ctx; the
 * CasADi work arrays are file-scope statics of wip_firmware.c, so wip_step is
 * NOT reentrant (one controller, called from one context at a time).
 */
#ifndef WIP_FIRMWARE_H
#define WIP_FIRMWARE_H

#include "wip_controller_dims.h"

#ifndef WIP_SINGLE
#define WIP_SINGLE 1
#endif

#if WIP_SINGLE
typedef float wip_real;
#else
typedef double wip_real;
#endif

/* Status codes of wip_init / wip_step, in the order wip_step checks them.  On any
 * non-zero status wip_step has written tau = {0, 0} (when tau != NULL). */
typedef enum {
    WIP_OK = 0,              /* torques computed, adaptive state advanced by one step */
    WIP_ERR_NULL = 1,        /* a NULL pointer argument (ctx, y, ref, tau; cfg of wip_init) */
    WIP_ERR_NOT_INIT = 2,    /* ctx was not initialised by a successful wip_init */
    WIP_ERR_Y_NONFINITE = 3, /* some y[i] is NaN or +-inf */
    WIP_ERR_REF_NONFINITE = 4, /* some ref[i] is NaN or +-inf */
    WIP_ERR_RANGE = 5,       /* some |y[i]| or |ref[i]| > cfg.input_limit (finite but absurd) */
    WIP_ERR_FALLEN = 6,      /* |theta| = |y[3]| >= cfg.fall_limit: vehicle has fallen */
    WIP_ERR_NUMERIC = 7,     /* controller produced a non-finite torque or adaptive state */
    WIP_ERR_CONFIG = 8,      /* a cfg value is NaN/inf or outside its range; ctx->bad_field names it */
    WIP_ERR_ADAPTIVE_RESET = 9, /* ctx->a was not finite: reset to wip_controller_init(c), tau = 0 */
    WIP_ERR_INIT_NUMERIC = 10, /* wip_init only: cfg is in range, but a trial step at the operating
                                * point or WIP_TRIAL_DEVIATION off it is not finite in this
                                * precision (every wip_step would be WIP_ERR_NUMERIC) */
    /* wip_step_sensors only (firmware generated with [sensors]), in the order it checks them
     * (after NULL, NOT_INIT, CONFIG; REF_NONFINITE and RANGE of ref come before these): */
    WIP_ERR_SENSOR_NONFINITE = 11, /* a gyro/accel value (or v_bat) is NaN or +-inf */
    WIP_ERR_IMU_SATURATED = 12, /* some |gyro[i]| >= gyro_range or |accel[i]| >= accel_range:
                                 * the sensor is at full scale, its reading is not the motion */
    WIP_ERR_IMU_DEAD = 13,   /* all six IMU values exactly 0, or |accel| < WIP_DEAD_ACCEL_FRACTION
                              * * g (nominal g): a balancing robot always feels about 1 g */
    WIP_ERR_ENCODER_JUMP = 14, /* an encoder moved more than encoder_cpr / 4 counts (a quarter
                                * wheel turn) in one sample: a glitch or a counter reset; the
                                * counter is re-synchronised (the next sample counts from it) */
    WIP_ERR_VBAT = 15        /* with motors: v_bat < v_bat_min (brown-out) or v_bat > input_limit */
} wip_status;

/* wip_init's trial steps: y = 0 (upright, at rest, on a reference at rest, ref = 0), then
 * y[i] = +WIP_TRIAL_DEVIATION and -WIP_TRIAL_DEVIATION in every state (m, rad, m/s, rad/s). */
#define WIP_TRIAL_DEVIATION 0.1

/* Run-time configuration.  Every field has an inclusive range
 * (WIP_CONFIG_FIELDS in wip_controller_dims.h), checked by wip_init and again
 * by every wip_step. */
typedef struct {
    wip_real dt;           /* sample time, s */
    wip_real tau_max;      /* torque saturation |tau_l|, |tau_r| <= tau_max, N*m */
    wip_real fall_limit;   /* |theta| fall limit, rad */
    wip_real input_limit;  /* |y[i]|, |ref[i]| range limit */
    wip_real c[WIP_N_C];   /* nominal parameters (kg, kg*m^2, m, m/s^2), then the gains */
#if WIP_HAS_SENSORS
    wip_real sens[WIP_N_SENS]; /* sensor, estimator and motor fields (WIP_CONFIG_FIELDS after c:
                                * gyro_range, accel_range, encoder_cpr, estimator.<q>, motors.<mp>,
                                * v_bat_min), wipcas/cgen/sensing.py */
#endif
} wip_config;

/* Field indices of wip_config, as reported in ctx->bad_field (c[i] is WIP_FIELD_C + i). */
enum { WIP_FIELD_NONE = -1, WIP_FIELD_DT = 0, WIP_FIELD_TAU_MAX, WIP_FIELD_FALL_LIMIT,
       WIP_FIELD_INPUT_LIMIT, WIP_FIELD_C };
/* sens[j] is field WIP_FIELD_SENS + j */
#define WIP_FIELD_SENS (WIP_FIELD_C + WIP_N_C)

#if WIP_HAS_SENSORS
#include <stdint.h>
/* One raw sample of the sensors (wip_step_sensors).  Units SI, body frame b of the IMU
 * (x_b forward, y_b = the axle to the left, z_b along the pendulum axis, up at theta = 0). */
typedef struct {
    wip_real gyro[3];   /* angular velocity of the body in b, rad/s */
    wip_real accel[3];  /* specific force in b, m/s^2 (about +g along z_b at rest) */
    int32_t enc[2];     /* the encoders' free-running counters [left, right], counts; they may
                         * wrap: only the int32 difference to the previous sample is used */
    wip_real v_bat;     /* battery voltage, V (used with motors; ignored without) */
} wip_sensors;
#endif

typedef struct {
    wip_real a[WIP_N_ADAPTIVE];  /* adaptive parameters, order in wip_controller_step.h */
    wip_config cfg;              /* copy of the configuration (re-checked by wip_step) */
    unsigned long n_steps;       /* successful steps */
    unsigned long n_saturated;   /* steps where at least one torque was clipped */
    unsigned long n_rejected;    /* calls of wip_step with non-zero status (ctx != NULL) */
    unsigned long n_adaptive_resets; /* resets of a to wip_controller_init(c) */
    int last_status;             /* wip_status of the last call */
    int bad_field;               /* WIP_ERR_CONFIG: index of the offending cfg field, else WIP_FIELD_NONE */
    unsigned int magic;          /* set by wip_init */
#if WIP_HAS_SENSORS
    wip_real z[WIP_N_Z];         /* estimator state (WIP_EST_STEP), valid once est_ready */
    wip_real y_hat[WIP_N_STATE]; /* the last estimate (wip_estimate), zeros before the first */
    wip_real pose0[3];           /* odometry origin [x, y, phi] of the next estimator init */
    wip_real u_prev[WIP_N_TAU];  /* torques commanded at the previous call (0 after a refusal) */
    int32_t enc_prev[2];         /* encoder counters of the previous accepted sample */
    int est_ready;               /* 0 until the first accepted sample initialises z */
#endif
} wip_ctx;

/* Initialise ctx: cfg is validated and copied, the counters are zeroed and the
 * adaptive state is set to wip_controller_init(cfg->c) (f-hat = 0, g-hat =
 * nominal g at rest).  Then three trial controller steps from that state (the
 * operating point and +-WIP_TRIAL_DEVIATION off it; outputs to scratch, ctx->a
 * untouched) must give finite torques and adaptive state.  Returns WIP_OK,
 * WIP_ERR_NULL (ctx or cfg NULL), WIP_ERR_CONFIG (ctx->bad_field names the
 * field), WIP_ERR_NUMERIC (wip_controller_init(c) not finite) or
 * WIP_ERR_INIT_NUMERIC (a trial step not finite; ctx->bad_field = WIP_FIELD_NONE);
 * on error ctx is uninitialised, but its counters are zero. */
int wip_init(wip_ctx *ctx, const wip_config *cfg);

/* WIP_OK, or WIP_ERR_CONFIG with *bad_field (if not NULL) set to the first
 * field that is NaN/inf or outside its range; WIP_ERR_NULL if cfg is NULL. */
int wip_config_check(const wip_config *cfg, int *bad_field);

/* Name of a wip_config field index ("dt", "tau_max", "nominal.m_p", "k1", ...;
 * "none" for WIP_FIELD_NONE, "unknown" otherwise). */
const char *wip_config_field_name(int field);

/* One controller sample: checks y/ref, computes tau (saturated to cfg.tau_max)
 * and advances ctx->a by one explicit-Euler step of dt.  Returns a wip_status. */
int wip_step(wip_ctx *ctx, const wip_real y[WIP_N_STATE], const wip_real ref[WIP_N_REF],
             wip_real tau[WIP_N_TAU]);

/* Reset ctx->a to wip_controller_init(ctx->cfg.c) (counted in ctx->n_adaptive_resets).
 * Returns WIP_OK, WIP_ERR_NULL, WIP_ERR_NOT_INIT, WIP_ERR_CONFIG or WIP_ERR_NUMERIC. */
int wip_reset_adaptive(wip_ctx *ctx);

/* Calls of wip_step with ctx == NULL since start-up (they have no ctx to be
 * counted in). */
unsigned long wip_n_rejected_null_ctx(void);

#if WIP_HAS_SENSORS
/* One sample from the raw sensors: checks s and ref (statuses above), runs the estimator
 * (WIP_EST_STEP: at the first accepted sample after wip_init / wip_estimator_reset it is
 * first initialised by WIP_EST_INIT from this sample and ctx->pose0), then the controller
 * exactly as wip_step on the estimate (RANGE, FALLEN, ADAPTIVE_RESET, NUMERIC; tau clipped to
 * tau_max) and, with motors (WIP_HAS_MOTORS), the inverse motor model wip_motor_duty at the
 * encoder rate 2 pi dcount / (encoder_cpr dt) and the measured v_bat.  out[2] = duties in
 * [-1, 1] with motors, else the torques (N*m).  Any non-zero status: out = {0, 0}.  A
 * sample refused before the estimator leaves z, y_hat and the counters' reference untouched
 * (except WIP_ERR_ENCODER_JUMP, which re-synchronises it); a sample the controller refuses
 * has advanced the estimator.  Returns a wip_status. */
int wip_step_sensors(wip_ctx *ctx, const wip_sensors *s, const wip_real ref[WIP_N_REF],
                     wip_real out[WIP_N_TAU]);

/* The estimate y_hat[7] of the last sample the estimator accepted (order of y), or NULL
 * (ctx NULL or not initialised, or no sample accepted yet). */
const wip_real *wip_estimate(const wip_ctx *ctx);

/* The next accepted sample re-initialises the estimator with the odometry origin
 * pose = [x, y, phi] (m, m, rad; NULL: 0, 0, 0).  wip_init sets it to 0.  Returns WIP_OK,
 * WIP_ERR_NULL, WIP_ERR_NOT_INIT or WIP_ERR_SENSOR_NONFINITE (pose not finite). */
int wip_estimator_reset(wip_ctx *ctx, const wip_real pose[3]);
#endif

/* Human-readable name of a status code (static string). */
const char *wip_status_name(int status);

#endif
