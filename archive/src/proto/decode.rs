//! Decoders from the archive's protobuf messages back into records; the inverse of
//! `messages::encode_period`. Unknown fields are skipped, so older readers keep working when a
//! field is added.

use super::wire::{Malformed, Value, fields};
use crate::records::{
    ActuatorsRecord, DisturbanceRecord, EventRecord, ImuRecord, LinkRecord, PeriodRecord,
    TruthRecord,
};

fn vec3(buf: &[u8]) -> Result<[f64; 3], Malformed> {
    let mut v = [0.0; 3];
    for field in fields(buf) {
        let (n, val) = field?;
        if let Some(slot) = (n as usize).checked_sub(1).and_then(|i| v.get_mut(i)) {
            *slot = val.as_f64();
        }
    }
    Ok(v)
}

fn motors(buf: &[u8]) -> Result<[f64; 4], Malformed> {
    let mut v = [0.0; 4];
    for field in fields(buf) {
        let (n, val) = field?;
        if let Some(slot) = (n as usize).checked_sub(1).and_then(|i| v.get_mut(i)) {
            *slot = val.as_f64();
        }
    }
    Ok(v)
}

/// Counts are clamped into the record's integer type rather than wrapped.
fn counts<T: TryFrom<i64> + Default + Copy, const N: usize>(
    buf: &[u8],
    zigzag: bool,
) -> Result<[T; N], Malformed> {
    let mut v = [T::default(); N];
    for field in fields(buf) {
        let (n, val) = field?;
        if let Some(slot) = (n as usize).checked_sub(1).and_then(|i| v.get_mut(i)) {
            let raw = if zigzag {
                i64::from(val.as_sint32())
            } else {
                i64::try_from(val.as_u64()).unwrap_or(i64::MAX)
            };
            *slot = T::try_from(raw).map_err(|_| Malformed)?;
        }
    }
    Ok(v)
}

/// Wire order x, y, z, w → record order `[w, x, y, z]`.
fn quat(buf: &[u8]) -> Result<[f64; 4], Malformed> {
    let mut q = [0.0; 4];
    for field in fields(buf) {
        let (n, val) = field?;
        let slot = match n {
            1 => 1,
            2 => 2,
            3 => 3,
            4 => 0,
            _ => continue,
        };
        if let Some(s) = q.get_mut(slot) {
            *s = val.as_f64();
        }
    }
    Ok(q)
}

fn f32x<const N: usize>(v: [f64; N]) -> [f32; N] {
    v.map(|x| x as f32)
}

/// Reads `k` (field 1) and hands every other field to `each`.
fn each_field<'a>(
    buf: &'a [u8],
    mut each: impl FnMut(u32, Value<'a>) -> Result<(), Malformed>,
) -> Result<u64, Malformed> {
    let mut k = 0;
    for field in fields(buf) {
        let (n, val) = field?;
        if n == 1 {
            k = val.as_u64();
        } else {
            each(n, val)?;
        }
    }
    Ok(k)
}

/// A period in reassembly: filled channel by channel, complete when `/link` arrives.
pub(crate) fn empty_period(k: u64, t_sim_ns: u64) -> PeriodRecord {
    PeriodRecord {
        k,
        t_sim_ns,
        wall_ns: 0,
        truth: TruthRecord {
            q: [1.0, 0.0, 0.0, 0.0],
            euler_deg: [0.0; 3],
            omega_rad_s: [0.0; 3],
            rotor_rpm: [0.0; 4],
        },
        imu: ImuRecord {
            gyro_counts: [0; 3],
            accel_counts: [0; 3],
            gyro_rad_s: [0.0; 3],
            accel_m_s2: [0.0; 3],
        },
        actuators: None,
        disturbance: DisturbanceRecord {
            torque_nm: [0.0; 3],
            pwm_offset_pct: [0.0; 4],
            active: false,
        },
        applied_torque_nm: [0.0; 3],
        link: LinkRecord {
            rtt_us: None,
            lateness_us: 0.0,
            missed: false,
            frames_sent: 0,
            frames_received: 0,
            frames_corrupt: 0,
            frames_dropped: 0,
            deadline_misses: 0,
        },
    }
}

/// Period index of a period message.
pub(crate) fn period_k(buf: &[u8]) -> Result<u64, Malformed> {
    each_field(buf, |_, _| Ok(()))
}

pub(crate) fn attitude(buf: &[u8], p: &mut PeriodRecord) -> Result<(), Malformed> {
    let t = &mut p.truth;
    each_field(buf, |n, v| {
        match n {
            2 => t.q = quat(v.as_bytes())?,
            3..=5 => {
                if let Some(slot) = t.euler_deg.get_mut(n as usize - 3) {
                    *slot = v.as_f64();
                }
            }
            _ => {}
        }
        Ok(())
    })
    .map(drop)
}

pub(crate) fn rates(buf: &[u8], p: &mut PeriodRecord) -> Result<(), Malformed> {
    let (truth, applied) = (&mut p.truth, &mut p.applied_torque_nm);
    each_field(buf, |n, v| {
        match n {
            2 => truth.omega_rad_s = vec3(v.as_bytes())?,
            3 => truth.rotor_rpm = motors(v.as_bytes())?,
            4 => *applied = vec3(v.as_bytes())?,
            _ => {}
        }
        Ok(())
    })
    .map(drop)
}

pub(crate) fn imu(buf: &[u8], p: &mut PeriodRecord) -> Result<(), Malformed> {
    let imu = &mut p.imu;
    each_field(buf, |n, v| {
        match n {
            2 => imu.gyro_counts = counts(v.as_bytes(), true)?,
            3 => imu.accel_counts = counts(v.as_bytes(), true)?,
            4 => imu.gyro_rad_s = vec3(v.as_bytes())?,
            5 => imu.accel_m_s2 = vec3(v.as_bytes())?,
            _ => {}
        }
        Ok(())
    })
    .map(drop)
}

pub(crate) fn actuators(buf: &[u8], p: &mut PeriodRecord) -> Result<(), Malformed> {
    let mut a = ActuatorsRecord {
        seq: 0,
        pwm: [0; 4],
        pwm_pct: [0.0; 4],
        armed: false,
        failsafe: false,
        saturated: false,
        estop: false,
        non_finite: false,
        controller: 0,
        torque_nm: [0.0; 3],
        dhat_nm: [0.0; 3],
        q_est: [1.0, 0.0, 0.0, 0.0],
        euler_est_deg: [0.0; 3],
        cycles: 0,
    };
    each_field(buf, |n, v| {
        match n {
            2 => a.seq = u16::try_from(v.as_u64()).map_err(|_| Malformed)?,
            3 => a.pwm = counts(v.as_bytes(), false)?,
            4 => a.pwm_pct = motors(v.as_bytes())?,
            5 => a.armed = v.as_bool(),
            6 => a.failsafe = v.as_bool(),
            7 => a.saturated = v.as_bool(),
            8 => a.estop = v.as_bool(),
            9 => a.non_finite = v.as_bool(),
            10 => a.controller = u8::try_from(v.as_u64()).map_err(|_| Malformed)?,
            11 => a.torque_nm = f32x(vec3(v.as_bytes())?),
            12 => a.dhat_nm = f32x(vec3(v.as_bytes())?),
            13 => a.q_est = f32x(quat(v.as_bytes())?),
            14 => a.euler_est_deg = vec3(v.as_bytes())?,
            15 => a.cycles = u16::try_from(v.as_u64()).map_err(|_| Malformed)?,
            _ => {}
        }
        Ok(())
    })?;
    p.actuators = Some(a);
    Ok(())
}

pub(crate) fn disturbance(buf: &[u8], p: &mut PeriodRecord) -> Result<(), Malformed> {
    let d = &mut p.disturbance;
    each_field(buf, |n, v| {
        match n {
            2 => d.torque_nm = vec3(v.as_bytes())?,
            3 => d.pwm_offset_pct = motors(v.as_bytes())?,
            4 => d.active = v.as_bool(),
            _ => {}
        }
        Ok(())
    })
    .map(drop)
}

pub(crate) fn link(buf: &[u8], p: &mut PeriodRecord) -> Result<(), Malformed> {
    let (l, wall_ns) = (&mut p.link, &mut p.wall_ns);
    each_field(buf, |n, v| {
        match n {
            2 => *wall_ns = v.as_u64(),
            3 => l.rtt_us = Some(v.as_f64()).filter(|x| !x.is_nan()),
            4 => l.lateness_us = v.as_f64(),
            5 => l.missed = v.as_bool(),
            6 => l.frames_sent = v.as_u64(),
            7 => l.frames_received = v.as_u64(),
            8 => l.frames_corrupt = v.as_u64(),
            9 => l.frames_dropped = v.as_u64(),
            10 => l.deadline_misses = v.as_u64(),
            _ => {}
        }
        Ok(())
    })
    .map(drop)
}

pub(crate) fn event(buf: &[u8], t_sim_ns: u64) -> Result<EventRecord, Malformed> {
    let mut ev = EventRecord {
        t_sim_ns,
        wall_ns: 0,
        kind: String::new(),
        detail: String::new(),
    };
    for field in fields(buf) {
        let (n, v) = field?;
        match n {
            1 => ev.wall_ns = v.as_u64(),
            2 => ev.kind = String::from_utf8_lossy(v.as_bytes()).into_owned(),
            3 => ev.detail = String::from_utf8_lossy(v.as_bytes()).into_owned(),
            _ => {}
        }
    }
    Ok(ev)
}
