/* See pd.h. Plain C11 and <math.h>; no allocation. */
#include "pd.h"

#include <math.h>
#include <string.h>

static void quat_normalise(float q[4])
{
    float n = sqrtf(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    if (n > 0.0f) {
        for (int i = 0; i < 4; i++) {
            q[i] /= n;
        }
    } else {
        q[0] = 1.0f;
        q[1] = q[2] = q[3] = 0.0f;
    }
}

void pd_init(pd_t *pd)
{
    memset(pd, 0, sizeof *pd);
    pd->q[0] = 1.0f;
}

void pd_set_vehicle(pd_t *pd, const hilrig_vehicle_t *v)
{
    pd->vehicle = *v;
    pd->have_vehicle = true;
}

void pd_reset(pd_t *pd)
{
    pd->have_attitude = false;
    pd->q[0] = 1.0f;
    pd->q[1] = pd->q[2] = pd->q[3] = 0.0f;
    pd->omega[0] = pd->omega[1] = pd->omega[2] = 0.0f;
}

/* Roll and pitch from the direction of gravity, zero yaw. */
static bool attitude_from_gravity(const float a[3], float q[4])
{
    float n = sqrtf(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]);
    if (!(n > 0.0f)) {
        return false;
    }
    float roll = atan2f(a[1], a[2]);
    float pitch = atan2f(-a[0], sqrtf(a[1] * a[1] + a[2] * a[2]));
    float cr = cosf(0.5f * roll), sr = sinf(0.5f * roll);
    float cp = cosf(0.5f * pitch), sp = sinf(0.5f * pitch);
    q[0] = cr * cp;
    q[1] = sr * cp;
    q[2] = cr * sp;
    q[3] = -sr * sp;
    return true;
}

void pd_imu(pd_t *pd, const hilrig_imu_t *imu)
{
    const float *w = imu->gyro_rad_s;
    const float *a = imu->accel_m_s2;
    pd->omega[0] = w[0];
    pd->omega[1] = w[1];
    pd->omega[2] = w[2];
    if (!pd->have_attitude) {
        pd->have_attitude = attitude_from_gravity(a, pd->q);
        return;
    }
    if (!(imu->dt_s > 0.0f)) {
        return;
    }
    float *q = pd->q;
    /* Correct the rate by the angle between measured and predicted "up" in body axes: the
     * accelerometer reads +g along world z, whose body-axis direction is the third row of the
     * rotation matrix of q. */
    float wc[3] = {w[0], w[1], w[2]};
    float n = sqrtf(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]);
    if (n > 0.0f) {
        float ax = a[0] / n, ay = a[1] / n, az = a[2] / n;
        float vx = 2.0f * (q[1] * q[3] - q[0] * q[2]);
        float vy = 2.0f * (q[0] * q[1] + q[2] * q[3]);
        float vz = q[0] * q[0] - q[1] * q[1] - q[2] * q[2] + q[3] * q[3];
        wc[0] += PD_FILTER_KP * (ay * vz - az * vy);
        wc[1] += PD_FILTER_KP * (az * vx - ax * vz);
        wc[2] += PD_FILTER_KP * (ax * vy - ay * vx);
    }
    /* q' = 1/2 q (x) (0, w), one Euler step, renormalised. */
    float h = 0.5f * imu->dt_s;
    float q0 = q[0], q1 = q[1], q2 = q[2], q3 = q[3];
    q[0] += h * (-q1 * wc[0] - q2 * wc[1] - q3 * wc[2]);
    q[1] += h * (q0 * wc[0] + q2 * wc[2] - q3 * wc[1]);
    q[2] += h * (q0 * wc[1] - q1 * wc[2] + q3 * wc[0]);
    q[3] += h * (q0 * wc[2] + q1 * wc[1] - q2 * wc[0]);
    quat_normalise(q);
}

void pd_state(pd_t *pd, const hilrig_state_t *s)
{
    memcpy(pd->q, s->q, sizeof pd->q);
    memcpy(pd->omega, s->omega_rad_s, sizeof pd->omega);
    quat_normalise(pd->q);
    pd->have_attitude = true;
}

/* Duty (fraction of 65535) of the PWM law at `rpm`, rounded, saturating. */
static uint16_t pwm_for_rpm(const hilrig_vehicle_t *v, float rpm)
{
    float percent = v->pwm_slope * rpm + v->pwm_intercept;
    float wire = percent * (65535.0f / 100.0f) + 0.5f;
    if (!(wire > 0.0f)) {
        return 0;
    }
    if (wire >= 65535.0f) {
        return 65535;
    }
    return (uint16_t)wire;
}

/*
 * '+' layout, x forward, y left, z up: motor 1 on +x (front), 2 on -y (right), 3 on -x (rear),
 * 4 on +y (left). Rotor i gives thrust k1 w_i^2 along +z; motors 2 and 4 give yaw reaction
 * torque +k2 w^2, motors 1 and 3 -k2 w^2. With u_i = w_i^2 and l the arm:
 *   thrust = k1 (u1 + u2 + u3 + u4)
 *   roll   = l k1 (u4 - u2)       (left up rolls right side down: +x)
 *   pitch  = l k1 (u3 - u1)       (rear up pitches nose down: +y)
 *   yaw    = k2 (u2 + u4 - u1 - u3)
 * Solved for u at hover thrust m g, each rotor clamped to [rpm_min, rpm_max].
 */
bool pd_mix(const hilrig_vehicle_t *v, const float torque_nm[3], uint16_t pwm[4])
{
    float sum = v->mass_kg * PD_GRAVITY / v->kappa1;       /* u1 + u2 + u3 + u4 */
    float roll = torque_nm[0] / (v->arm_m * v->kappa1);    /* u4 - u2 */
    float pitch = torque_nm[1] / (v->arm_m * v->kappa1);   /* u3 - u1 */
    float yaw = torque_nm[2] / v->kappa2;                  /* u2 + u4 - u1 - u3 */
    float u[4] = {
        0.25f * sum - 0.5f * pitch - 0.25f * yaw,
        0.25f * sum - 0.5f * roll + 0.25f * yaw,
        0.25f * sum + 0.5f * pitch - 0.25f * yaw,
        0.25f * sum + 0.5f * roll + 0.25f * yaw,
    };
    float lo = v->rpm_min * v->rpm_min;
    float hi = v->rpm_max * v->rpm_max;
    bool clamped = false;
    for (int i = 0; i < 4; i++) {
        float rpm;
        if (u[i] >= lo && u[i] <= hi) {
            rpm = sqrtf(u[i]);
        } else if (u[i] > hi) {
            rpm = v->rpm_max;
            clamped = true;
        } else { /* below the minimum, or not a number */
            rpm = v->rpm_min;
            clamped = true;
        }
        pwm[i] = pwm_for_rpm(v, rpm);
    }
    return clamped;
}

void pd_control(const pd_t *pd, uint16_t stop_pwm, hilrig_reply_t *out)
{
    memset(out, 0, sizeof *out);
    memcpy(out->q_est, pd->q, sizeof out->q_est);
    if (!pd->have_vehicle || !pd->have_attitude) {
        for (int i = 0; i < 4; i++) {
            out->pwm[i] = stop_pwm;
        }
        return;
    }
    const float *J = pd->vehicle.inertia_kg_m2;
    const float *w = pd->omega;
    float kp = PD_WN_RAD_S * PD_WN_RAD_S;
    float kd = 2.0f * PD_ZETA * PD_WN_RAD_S;
    /* Error towards the identity: the vector part of q, taken in the hemisphere q0 >= 0, is
     * sin(angle/2) times the rotation axis; twice it is the rotation vector for small
     * angles. */
    float s = pd->q[0] < 0.0f ? -1.0f : 1.0f;
    for (int i = 0; i < 3; i++) {
        float e = 2.0f * s * pd->q[i + 1];
        out->torque_nm[i] = J[i] * (-kp * e - kd * w[i]);
    }
    /* Cancel the gyroscopic term w x (J w). */
    float Jw[3] = {J[0] * w[0], J[1] * w[1], J[2] * w[2]};
    out->torque_nm[0] += w[1] * Jw[2] - w[2] * Jw[1];
    out->torque_nm[1] += w[2] * Jw[0] - w[0] * Jw[2];
    out->torque_nm[2] += w[0] * Jw[1] - w[1] * Jw[0];
    out->saturated = pd_mix(&pd->vehicle, out->torque_nm, out->pwm);
}
