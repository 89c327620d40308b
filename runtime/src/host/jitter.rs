//! Loop timing: how late each tick woke after its absolute deadline, as a
//! fixed-bin histogram (no allocation per tick), and the tick's work time.

use core::fmt;

/// Upper bin edges [µs]; the last bin takes everything above.
pub const EDGES_US: [u64; 10] = [10, 20, 50, 100, 200, 500, 1000, 2000, 5000, u64::MAX];

#[derive(Debug, Clone, PartialEq, Default)]
pub struct Jitter {
    pub bins: [u64; EDGES_US.len()],
    pub count: u64,
    pub max_late_us: u64,
    sum_late_us: u64,
    pub max_work_us: u64,
    sum_work_us: u64,
    /// Ticks whose work ran past the next deadline.
    pub overruns: u64,
}

impl Jitter {
    /// Record one tick: woke `late_us` after its deadline, worked `work_us`, period `period_us`.
    pub fn record(&mut self, late_us: u64, work_us: u64, period_us: u64) {
        let bin = EDGES_US.iter().position(|&e| late_us < e).unwrap_or(EDGES_US.len() - 1);
        self.bins[bin] += 1;
        self.count += 1;
        self.max_late_us = self.max_late_us.max(late_us);
        self.sum_late_us += late_us;
        self.max_work_us = self.max_work_us.max(work_us);
        self.sum_work_us += work_us;
        self.overruns += (late_us + work_us > period_us) as u64;
    }

    pub fn mean_late_us(&self) -> f64 {
        self.sum_late_us as f64 / self.count.max(1) as f64
    }

    pub fn mean_work_us(&self) -> f64 {
        self.sum_work_us as f64 / self.count.max(1) as f64
    }

    /// The upper edge of the bin holding the `q`-quantile of the lateness [µs]
    /// (`u64::MAX`: above the last finite edge).
    pub fn quantile_bound_us(&self, q: f64) -> u64 {
        let target = (q * self.count as f64).ceil() as u64;
        let mut seen = 0;
        for (i, &n) in self.bins.iter().enumerate() {
            seen += n;
            if seen >= target.max(1) {
                return EDGES_US[i];
            }
        }
        EDGES_US[EDGES_US.len() - 1]
    }
}

impl fmt::Display for Jitter {
    /// The histogram, one bin per line with a bar, then the summary.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "loop jitter: wake-up lateness after each absolute 5 ms deadline, {} ticks", self.count)?;
        let widest = self.bins.iter().copied().max().unwrap_or(0).max(1);
        let mut lower = 0;
        for (i, &n) in self.bins.iter().enumerate() {
            let label = match EDGES_US[i] {
                u64::MAX => std::format!("≥ {lower} µs"),
                e => std::format!("{lower}–{e} µs"),
            };
            let bar = "#".repeat((n * 40).div_ceil(widest) as usize);
            writeln!(f, "  {label:>14} {n:>8}  {bar}")?;
            lower = EDGES_US[i];
        }
        write!(
            f,
            "  late: mean {:.0} µs, max {} µs; work: mean {:.0} µs, max {} µs; overruns {}",
            self.mean_late_us(),
            self.max_late_us,
            self.mean_work_us(),
            self.max_work_us,
            self.overruns
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_land_in_their_bins_and_the_quantiles_bound_them() {
        let mut j = Jitter::default();
        for late in [0, 5, 9, 10, 15, 60, 60, 60, 3000, 9000] {
            j.record(late, 100, 5000);
        }
        assert_eq!(j.bins, [3, 2, 0, 3, 0, 0, 0, 0, 1, 1]);
        assert_eq!((j.count, j.max_late_us, j.overruns), (10, 9000, 1), "9000 + 100 µs passes the next deadline");
        assert_eq!(j.quantile_bound_us(0.5), 20, "the 5th of 10 samples is 15 µs: bin 10–20");
        assert_eq!(j.quantile_bound_us(0.8), 100, "the 8th is 60 µs");
        assert_eq!(j.quantile_bound_us(0.3), 10);
        assert_eq!(j.quantile_bound_us(1.0), u64::MAX);
        assert!((j.mean_late_us() - 1221.9).abs() < 1e-9);
        let text = j.to_string();
        assert!(text.contains("50–100 µs        3") && text.contains("≥ 5000 µs        1"), "{text}");
    }
}
