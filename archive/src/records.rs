//! Plain record structs the trial engine fills once per control period; this crate knows nothing
//! of the wire protocol or the plant model, so the engine converts its own types into these.

use std::collections::BTreeMap;
use std::path::PathBuf;

use serde::{Deserialize, Serialize};

/// Everything recorded for one control period k.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PeriodRecord {
    /// Period index k.
    pub k: u64,
    /// Simulation time at the start of the period. Also the MCAP log and publish time.
    pub t_sim_ns: u64,
    /// Wall clock since the trial started.
    pub wall_ns: u64,
    /// The plant's true state.
    pub truth: TruthRecord,
    /// The IMU sample sent to the board for this period.
    pub imu: ImuRecord,
    /// The board's reply; `None` when the reply was missed or dropped.
    pub actuators: Option<ActuatorsRecord>,
    /// The disturbance the scheduler applied over this period.
    pub disturbance: DisturbanceRecord,
    /// Body torque the plant's actuators actually produced (after motor lag and saturation).
    pub applied_torque_nm: [f64; 3],
    /// Link timing and counters.
    pub link: LinkRecord,
}

/// The plant's true state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TruthRecord {
    /// Attitude quaternion `[w, x, y, z]`, body to world.
    pub q: [f64; 4],
    /// Euler angles `[roll, pitch, yaw]` in degrees.
    pub euler_deg: [f64; 3],
    /// Body angular velocity.
    pub omega_rad_s: [f64; 3],
    /// Rotor speeds of motors 1–4.
    pub rotor_rpm: [f64; 4],
}

/// One IMU sample, raw and in SI units.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImuRecord {
    /// Gyro counts as sent on the wire.
    pub gyro_counts: [i16; 3],
    /// Accelerometer counts as sent on the wire.
    pub accel_counts: [i16; 3],
    /// Gyro sample in SI units.
    pub gyro_rad_s: [f64; 3],
    /// Accelerometer sample in SI units.
    pub accel_m_s2: [f64; 3],
}

/// The board's actuator reply and its telemetry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActuatorsRecord {
    /// Sequence number of the IMU frame this answers.
    pub seq: u16,
    /// PWM duty in wire units (duty × 65535).
    pub pwm: [u16; 4],
    /// PWM duty in percent.
    pub pwm_pct: [f64; 4],
    /// Outputs follow the controller.
    pub armed: bool,
    /// The board's failsafe is active.
    pub failsafe: bool,
    /// The mixer saturated at least one motor.
    pub saturated: bool,
    /// The emergency stop is latched.
    pub estop: bool,
    /// The controller produced a non-finite value and the board fell back to minimum PWM.
    pub non_finite: bool,
    /// Running controller, as the wire's `ControllerKind` discriminant (status bits 6–7).
    pub controller: u8,
    /// Commanded body torque.
    pub torque_nm: [f32; 3],
    /// Disturbance estimate d̂.
    pub dhat_nm: [f32; 3],
    /// Estimated attitude quaternion `[w, x, y, z]`.
    pub q_est: [f32; 4],
    /// Estimated Euler angles `[roll, pitch, yaw]` in degrees.
    pub euler_est_deg: [f64; 3],
    /// CPU cycles the board spent on the period.
    pub cycles: u16,
}

/// The disturbance applied over a period.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DisturbanceRecord {
    /// External body torque.
    pub torque_nm: [f64; 3],
    /// PWM offsets added to motors 1–4, in percent.
    pub pwm_offset_pct: [f64; 4],
    /// A disturbance window is active.
    pub active: bool,
}

/// Link timing and cumulative counters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LinkRecord {
    /// Round trip IMU frame → actuator frame; `None` when no reply arrived.
    pub rtt_us: Option<f64>,
    /// How late the period started against its deadline.
    pub lateness_us: f64,
    /// The reply for this period was missed.
    pub missed: bool,
    /// Frames sent so far.
    pub frames_sent: u64,
    /// Frames received so far.
    pub frames_received: u64,
    /// Frames that failed CRC or decoding so far.
    pub frames_corrupt: u64,
    /// Frames dropped (overrun, stale sequence) so far.
    pub frames_dropped: u64,
    /// Periods whose deadline was missed so far.
    pub deadline_misses: u64,
}

/// Something that happened during a trial.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EventRecord {
    /// Simulation time; the MCAP log time.
    pub t_sim_ns: u64,
    /// Wall clock since the trial started.
    pub wall_ns: u64,
    /// What happened: see [`event_kind`] for the names the rig uses.
    pub kind: String,
    /// Free text: the abort reason, the board's log line, ...
    pub detail: String,
}

/// Names for [`EventRecord::kind`], so the engine and the dashboard agree on spelling.
pub mod event_kind {
    /// The board armed.
    pub const ARMED: &str = "armed";
    /// The board disarmed.
    pub const DISARMED: &str = "disarmed";
    /// The board's failsafe tripped.
    pub const FAILSAFE: &str = "failsafe";
    /// Emergency stop.
    pub const ESTOP: &str = "estop";
    /// The trial was aborted; the detail says why.
    pub const ABORT: &str = "abort";
    /// A line of the board's log.
    pub const LOG: &str = "log";
    /// A link fault was injected or detected.
    pub const LINK_FAULT: &str = "link_fault";
    /// A disturbance window started; figures use the first one as the time origin.
    pub const DISTURBANCE_ONSET: &str = "disturbance_onset";
    /// A line a board program (`exec:`, the virtual board) wrote on its standard error.
    pub const BOARD_STDERR: &str = "board_stderr";
    /// A board program exited during its trial: how, and its last lines.
    pub const BOARD_EXIT: &str = "board_exit";
}

/// Who ran what: written as the MCAP metadata record [`TrialMetadata::RECORD_NAME`] before the
/// first message, so even a file cut short carries it.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TrialMetadata {
    /// Catalog id of the trial.
    pub trial_id: String,
    /// Version of the rig software.
    pub rig_version: String,
    /// Seed of every RNG in the trial.
    pub seed: u64,
    /// Host name of the machine that ran the trial.
    pub host: String,
    /// The full trial configuration as JSON.
    pub config_json: String,
    /// The board's Hello frame as JSON.
    pub hello_json: String,
    /// Anything else worth keeping (board port, git revision, operator, ...).
    pub extra: BTreeMap<String, String>,
}

impl TrialMetadata {
    /// Name of the MCAP metadata record.
    pub const RECORD_NAME: &'static str = "hilrig.trial";

    pub(crate) fn to_map(&self) -> BTreeMap<String, String> {
        let mut map = self.extra.clone();
        map.insert("trial_id".into(), self.trial_id.clone());
        map.insert("rig_version".into(), self.rig_version.clone());
        map.insert("seed".into(), self.seed.to_string());
        map.insert("host".into(), self.host.clone());
        map.insert("config_json".into(), self.config_json.clone());
        map.insert("hello_json".into(), self.hello_json.clone());
        map
    }

    /// Inverse of `to_map`; a seed that does not parse stays in `extra` so nothing is lost.
    pub(crate) fn from_map(mut map: BTreeMap<String, String>) -> Self {
        let mut take = |key: &str| map.remove(key).unwrap_or_default();
        let trial_id = take("trial_id");
        let rig_version = take("rig_version");
        let host = take("host");
        let config_json = take("config_json");
        let hello_json = take("hello_json");
        let seed = match map.get("seed").map(|s| s.parse::<u64>()) {
            Some(Ok(seed)) => {
                map.remove("seed");
                seed
            }
            _ => 0,
        };
        Self {
            trial_id,
            rig_version,
            seed,
            host,
            config_json,
            hello_json,
            extra: map,
        }
    }
}

/// What [`crate::Recorder::finish`] reports.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ArchiveSummary {
    /// The MCAP file.
    pub path: PathBuf,
    /// Size of the finished file.
    pub bytes: u64,
    /// MCAP messages written, over all channels.
    pub messages: u64,
    /// Periods recorded.
    pub periods: u64,
    /// Events recorded.
    pub events: u64,
    /// Chunks closed (by size or by the wall-clock flush interval).
    pub chunks: u64,
}
