//! The bridge's account of where each armed sample's time went.

/// Where each armed sample's time went: said on standard error when the link closes (the trial
/// keeps it in its log and archive), so a trial with misses shows whether SITL was late or
/// silent, or the bridge was.
#[derive(Debug, Default)]
pub struct Timing {
    /// Answered with a motor packet that came in answer to this sample's flight-dynamics packet.
    pub fresh: u64,
    /// Answered with a packet that came after the previous sample's wait.
    pub late: u64,
    /// Not sent to SITL: a newer frame was already waiting (the bridge was descheduled).
    pub stale: u64,
    /// Nothing to answer with: SITL sent no motor packet since the last answer.
    pub none: u64,
    /// Flight-dynamics packet sent → fresh motor packet received, µs.
    pub fdm_to_motor_us: Vec<f32>,
    /// Frame read → answer written, µs (answered samples).
    pub turnaround_us: Vec<f32>,
}

impl Timing {
    /// One line: each kind's share and the quantiles.
    pub fn summary(&mut self) -> String {
        fn q(v: &mut [f32], p: f64) -> f32 {
            if v.is_empty() {
                return f32::NAN;
            }
            v.sort_by(f32::total_cmp);
            v[((v.len() - 1) as f64 * p).round() as usize]
        }
        let n = self.fresh + self.late + self.stale + self.none;
        let pct = |x: u64| {
            if n == 0 {
                0.0
            } else {
                x as f64 * 100.0 / n as f64
            }
        };
        let m = &mut self.fdm_to_motor_us;
        let (m50, m90, m99) = (q(m, 0.5), q(m, 0.9), q(m, 0.99));
        let t = &mut self.turnaround_us;
        let (t50, t99) = (q(t, 0.5), q(t, 0.99));
        format!(
            "timing of {n} samples: fresh {:.1} % (FDM → motor packet p50/p90/p99 \
             {m50:.0}/{m90:.0}/{m99:.0} µs), late {:.1} %, stale {:.1} % (a newer frame \
             waiting), unanswered {:.1} % (no motor packet since the last answer); frame → \
             answer p50/p99 {t50:.0}/{t99:.0} µs",
            pct(self.fresh),
            pct(self.late),
            pct(self.stale),
            pct(self.none),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_summary_gives_each_kind_its_share_and_the_quantiles() {
        let mut t = Timing {
            fresh: 7,
            late: 1,
            stale: 0,
            none: 2,
            fdm_to_motor_us: vec![500.0, 100.0, 300.0, 200.0, 400.0, 600.0, 700.0],
            turnaround_us: vec![50.0; 8],
        };
        let line = t.summary();
        assert!(
            line.starts_with("timing of 10 samples: fresh 70.0 %"),
            "{line}"
        );
        assert!(line.contains("p50/p90/p99 400/600/700 µs"), "{line}");
        assert!(line.contains("late 10.0 %, stale 0.0 %"), "{line}");
        assert!(line.contains("unanswered 20.0 %"), "{line}");
        assert!(line.contains("answer p50/p99 50/50 µs"), "{line}");
    }
}
