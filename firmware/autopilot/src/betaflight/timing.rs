//! The bridge's account of where each armed sample's time went.

use std::time::Duration;

/// Histogram bins, each this many µs wide; the last also holds everything beyond.
const BIN_US: u64 = 10;
const BINS: usize = 1000;

/// Where each armed sample's time went: said on standard error when the link closes (the trial
/// keeps it in its log and archive), so a trial with misses shows whether SITL was late or
/// silent, or the bridge was. Fixed-size: an hour at 4 kHz costs what a second does.
#[derive(Debug)]
pub struct Timing {
    fresh: u64,
    late: u64,
    stale: u64,
    none: u64,
    /// Unanswered samples in a row now, the most in a row, and how many such runs (all, and of
    /// ten or more).
    run: u64,
    longest_run: u64,
    runs: u64,
    runs_of_ten: u64,
    /// Flight-dynamics packet sent → fresh motor packet received.
    fdm_to_motor: Histogram,
    /// Frame read → answer written (answered samples).
    turnaround: Histogram,
}

impl Default for Timing {
    fn default() -> Self {
        Self {
            fresh: 0,
            late: 0,
            stale: 0,
            none: 0,
            run: 0,
            longest_run: 0,
            runs: 0,
            runs_of_ten: 0,
            fdm_to_motor: Histogram::new(),
            turnaround: Histogram::new(),
        }
    }
}

impl Timing {
    /// Answered with a motor packet that came `after` this sample's flight-dynamics packet.
    pub fn fresh(&mut self, after: Duration) {
        self.fresh += 1;
        self.fdm_to_motor.add(after);
        self.end_run();
    }
    /// Answered with a packet that came after the previous sample's wait.
    pub fn late(&mut self) {
        self.late += 1;
        self.end_run();
    }
    /// Not sent to SITL: a newer frame was already waiting (the bridge was descheduled).
    pub fn stale(&mut self) {
        self.stale += 1;
        self.end_run();
    }
    /// Nothing to answer with: SITL sent no motor packet since the last answer.
    pub fn unanswered(&mut self) {
        self.none += 1;
        self.run += 1;
    }
    /// An answer written `after` its frame was read.
    pub fn answered(&mut self, after: Duration) {
        self.turnaround.add(after);
    }

    fn end_run(&mut self) {
        if self.run > 0 {
            self.runs += 1;
            self.runs_of_ten += u64::from(self.run >= 10);
            self.longest_run = self.longest_run.max(self.run);
            self.run = 0;
        }
    }

    /// One line: each kind's share, the quantiles, the runs of unanswered samples.
    pub fn summary(&mut self) -> String {
        self.end_run();
        let n = self.fresh + self.late + self.stale + self.none;
        let pct = |x: u64| {
            if n == 0 {
                0.0
            } else {
                x as f64 * 100.0 / n as f64
            }
        };
        let m = &self.fdm_to_motor;
        let (m50, m90, m99) = (m.quantile(0.5), m.quantile(0.9), m.quantile(0.99));
        let t = &self.turnaround;
        let (t50, t99) = (t.quantile(0.5), t.quantile(0.99));
        format!(
            "timing of {n} samples: fresh {:.1} % (FDM → motor packet p50/p90/p99 \
             {m50:.0}/{m90:.0}/{m99:.0} µs), late {:.1} %, stale {:.1} % (a newer frame \
             waiting), unanswered {:.1} % (no motor packet since the last answer; {} runs, {} of \
             ten or more, the longest {}); frame → answer p50/p99 {t50:.0}/{t99:.0} µs",
            pct(self.fresh),
            pct(self.late),
            pct(self.stale),
            pct(self.none),
            self.runs,
            self.runs_of_ten,
            self.longest_run,
        )
    }
}

/// Durations in [`BIN_US`]-wide bins.
#[derive(Debug)]
struct Histogram {
    bins: Box<[u64; BINS]>,
    n: u64,
}

impl Histogram {
    fn new() -> Self {
        Self {
            bins: Box::new([0; BINS]),
            n: 0,
        }
    }

    fn add(&mut self, d: Duration) {
        let bin = usize::try_from(d.as_micros() / u128::from(BIN_US)).unwrap_or(BINS);
        self.bins[bin.min(BINS - 1)] += 1;
        self.n += 1;
    }

    /// The `p` quantile (nearest rank), µs, to the bin's lower edge; NaN when empty.
    fn quantile(&self, p: f64) -> f64 {
        if self.n == 0 {
            return f64::NAN;
        }
        let rank = ((self.n - 1) as f64 * p).round() as u64;
        let mut seen = 0;
        for (i, &c) in self.bins.iter().enumerate() {
            seen += c;
            if seen > rank {
                return (i as u64 * BIN_US) as f64;
            }
        }
        ((BINS as u64 - 1) * BIN_US) as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_summary_gives_each_kind_its_share_and_the_quantiles() {
        let mut t = Timing::default();
        for us in [500, 100, 300, 200, 400, 600, 700] {
            t.fresh(Duration::from_micros(us));
        }
        t.unanswered();
        t.late();
        t.unanswered();
        for _ in 0..8 {
            t.answered(Duration::from_micros(50));
        }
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

    #[test]
    fn runs_of_unanswered_samples_are_counted_and_the_longest_kept() {
        let mut t = Timing::default();
        for _ in 0..12 {
            t.unanswered();
        }
        t.fresh(Duration::from_micros(20_000));
        for _ in 0..3 {
            t.unanswered();
        }
        let line = t.summary();
        assert!(
            line.contains("2 runs, 1 of ten or more, the longest 12"),
            "{line}"
        );
        // Past the last bin (10 ms) a duration counts in the last.
        assert!(line.contains("p50/p90/p99 9990/9990/9990 µs"), "{line}");
    }
}
