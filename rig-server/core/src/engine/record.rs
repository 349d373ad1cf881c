//! A period as the archive records it and as live viewers see it.

use hilrig_archive::{
    ActuatorsRecord, DisturbanceRecord, ImuRecord, LinkRecord, PeriodRecord, TruthRecord,
};
use protocol::{Actuators, Status};

use super::flight::{Flight, Period};
use super::report::TrialReport;
use super::{LiveSample, Trial, ns};

/// A PWM command (duty × 65535) as % duty.
pub(super) fn pwm_to_pct(pwm: u16) -> f64 {
    f64::from(pwm) / 65535.0 * 100.0
}

/// The archive's record of period `k`: the truth and the sample sent (before the step), the
/// answer, what the plant applied, the link's figures so far.
pub(super) fn period(p: &Period, wall_ns: u64, report: &TrialReport) -> PeriodRecord {
    let (k, t, lateness_us, answer) = (p.k, p.t, p.lateness_us, &p.answer);
    let (truth, imu, step) = (&p.sent.truth, &p.sent.imu, &p.actuated.step);
    PeriodRecord {
        k,
        t_sim_ns: ns(t),
        wall_ns,
        truth: TruthRecord {
            q: truth.q,
            euler_deg: truth.euler_deg,
            omega_rad_s: truth.omega_rad_s,
            rotor_rpm: truth.rotor_rpm,
        },
        imu: ImuRecord {
            gyro_counts: imu.gyro_counts,
            accel_counts: imu.accel_counts,
            gyro_rad_s: imu.gyro_rad_s,
            accel_m_s2: imu.accel_m_s2,
        },
        actuators: answer.reply.map(|r| actuators_record(&r)),
        disturbance: DisturbanceRecord {
            torque_nm: step.disturbance_torque_nm,
            pwm_offset_pct: step.pwm_offset_pct,
            active: step.disturbance_torque_nm.iter().any(|v| *v != 0.0)
                || step.pwm_offset_pct.iter().any(|v| *v != 0.0),
        },
        applied_torque_nm: step.actuator_torque_nm,
        link: LinkRecord {
            rtt_us: answer.rtt_us,
            lateness_us,
            missed: answer.reply.is_none(),
            frames_sent: report.frames_sent,
            frames_received: report.frames_received,
            frames_corrupt: report.frames_corrupt,
            frames_dropped: report.frames_dropped,
            deadline_misses: report.deadline_misses,
        },
    }
}

/// The live sample of period `k` (decimated by the caller).
pub(super) fn live(trial: &Trial<'_>, flight: &Flight<'_>, p: &Period) -> LiveSample {
    let (k, t, lateness_us, answer, a) = (p.k, p.t, p.lateness_us, &p.answer, &p.actuated);
    let truth = &p.sent.truth;
    let reply = answer.reply;
    LiveSample {
        t_s: t,
        k,
        periods: trial.spec.periods(),
        euler_deg: truth.euler_deg,
        omega_rad_s: truth.omega_rad_s,
        q: truth.q,
        q_est: reply.map(|r| r.q_est.to_quat().map(f64::from)),
        pwm: reply.map(|r| r.pwm),
        torque_nm: a.torque_cmd,
        disturbance_nm: a.step.disturbance_torque_nm,
        pwm_pct: reply.map(|r| r.pwm.map(pwm_to_pct)).unwrap_or([0.0; 4]),
        rtt_us: flight.last_rtt,
        lateness_us,
        armed: trial.last_status.has(Status::ARMED),
        failsafe: trial.last_status.has(Status::FAILSAFE),
        estop: trial.last_status.has(Status::ESTOP_LATCHED),
    }
}

/// The archive's record of a board's answer.
fn actuators_record(r: &Actuators) -> ActuatorsRecord {
    let q = r.q_est.to_quat();
    let qd = q.map(f64::from);
    ActuatorsRecord {
        seq: r.seq,
        pwm: r.pwm,
        pwm_pct: r.pwm.map(pwm_to_pct),
        armed: r.status.has(Status::ARMED),
        failsafe: r.status.has(Status::FAILSAFE),
        saturated: r.status.has(Status::SATURATED),
        estop: r.status.has(Status::ESTOP_LATCHED),
        non_finite: r.status.has(Status::NON_FINITE),
        controller: r.status.controller().map(|c| c as u8).unwrap_or(u8::MAX),
        torque_nm: r.torque_nm,
        dhat_nm: r.dhat_nm,
        q_est: q,
        euler_est_deg: plant_model::euler_zyx_deg(qd),
        cycles: r.cycles,
    }
}
