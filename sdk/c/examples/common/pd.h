/*
 * A small attitude controller for a '+' quadrotor, as a user of the hilrig C SDK might write
 * it: a Mahony-style complementary filter on the IMU, a PD law on the quaternion error towards
 * level (the identity attitude), and a mixer to PWM duty through the vehicle's PWM law.
 *
 * The vehicle (inertia, mass, arm, rotor coefficients and limits, PWM law) is whatever the
 * host sent last with SetVehicle; until one arrives the controller commands the stop PWM.
 */
#ifndef PD_H
#define PD_H

#include <stdbool.h>
#include <stdint.h>

#include "hilrig.h"

/* Closed-loop bandwidth of each axis (rad/s) and damping ratio: kp = wn^2, kd = 2 zeta wn,
 * multiplied by that axis' moment of inertia. */
#define PD_WN_RAD_S 12.0f
#define PD_ZETA 0.8f
/* Proportional gain of the filter's accelerometer correction, rad/s: tilt errors decay with a
 * time constant of about 1/PD_FILTER_KP seconds. */
#define PD_FILTER_KP 1.0f
/* Gravity the PWM law's hover point is computed with, m/s^2. */
#define PD_GRAVITY 9.81f

typedef struct {
    /* The vehicle, from the last SetVehicle event. */
    bool have_vehicle;
    hilrig_vehicle_t vehicle;
    /* Attitude estimate, w x y z, body to world; valid once the first sample arrived. */
    bool have_attitude;
    float q[4];
    /* Body rate of the last sample, rad/s. */
    float omega[3];
} pd_t;

/* No vehicle, no attitude. */
void pd_init(pd_t *pd);
/* Use this vehicle from now on. */
void pd_set_vehicle(pd_t *pd, const hilrig_vehicle_t *v);
/* Forget the attitude estimate (the next sample starts it again from the accelerometer). */
void pd_reset(pd_t *pd);
/* Filter one IMU sample (SI fields; dt_s == 0 means do not integrate). */
void pd_imu(pd_t *pd, const hilrig_imu_t *imu);
/* Take the true state (truth mode). */
void pd_state(pd_t *pd, const hilrig_state_t *s);
/* The PD law and the mixer at the current estimate: fills every field of *out. stop_pwm is
 * what to command when there is no vehicle or attitude yet. */
void pd_control(const pd_t *pd, uint16_t stop_pwm, hilrig_reply_t *out);

/* The mixer alone: body torque (N m) at hover thrust to four PWM commands (fractions of
 * 65535); returns true when a rotor had to be clamped to its speed limits. */
bool pd_mix(const hilrig_vehicle_t *v, const float torque_nm[3], uint16_t pwm[4]);

#endif /* PD_H */
