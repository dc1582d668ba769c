//! Clocks and the period schedule.

use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use pbvs_core::Timestamp;

/// A wall clock in nanoseconds since the UNIX epoch, shifted by `offset_ns` (a simulated camera's
/// clock that disagrees with the servo's).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Clock {
    /// Added to the system clock (ns).
    pub offset_ns: i64,
}

impl Clock {
    /// The system clock.
    #[must_use]
    pub fn system() -> Self {
        Self { offset_ns: 0 }
    }

    /// Now.
    #[must_use]
    pub fn now(&self) -> Timestamp {
        let ns = SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos() as i64);
        Timestamp(ns.saturating_add(self.offset_ns).max(0) as u64)
    }
}

/// Absolute-deadline scheduling: period `k` starts at `start + k·T`, whatever the previous ones
/// took (no drift). A period that overruns its deadline is a miss; the schedule then skips to the
/// next deadline still ahead.
#[derive(Clone, Debug)]
pub struct Schedule {
    start: Instant,
    period: Duration,
    k: u64,
    started: Instant,
    /// Statistics so far.
    pub stats: TimingStats,
}

/// Per-period timing: compute time (wake-up to command sent), wake-up lateness, deadline misses.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TimingStats {
    /// Periods completed.
    pub periods: u64,
    /// Periods whose command left after the period's deadline.
    pub misses: u64,
    /// Deadlines skipped after overruns.
    pub skipped: u64,
    /// Compute time of each period (µs).
    pub compute_us: Vec<f64>,
    /// Wake-up lateness of each period after its deadline (µs).
    pub lateness_us: Vec<f64>,
}

fn quantile(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s[((s.len() - 1) as f64 * q).round() as usize]
}

impl TimingStats {
    /// `(median, p99, max)` of the compute times (µs).
    #[must_use]
    pub fn compute(&self) -> (f64, f64, f64) {
        (quantile(&self.compute_us, 0.5), quantile(&self.compute_us, 0.99), quantile(&self.compute_us, 1.0))
    }

    /// `(median, p99, max)` of the wake-up lateness, the schedule's jitter (µs).
    #[must_use]
    pub fn jitter(&self) -> (f64, f64, f64) {
        (
            quantile(&self.lateness_us, 0.5),
            quantile(&self.lateness_us, 0.99),
            quantile(&self.lateness_us, 1.0),
        )
    }

    /// One line for a report.
    #[must_use]
    pub fn summary(&self) -> String {
        let (c50, c99, cmax) = self.compute();
        let (j50, j99, jmax) = self.jitter();
        format!(
            "{} periods, {} deadline misses ({} skipped); compute {c50:.0}/{c99:.0}/{cmax:.0} µs, \
             wake-up lateness {j50:.0}/{j99:.0}/{jmax:.0} µs (median/p99/max)",
            self.periods, self.misses, self.skipped
        )
    }
}

impl Schedule {
    /// A schedule whose period 0 starts now.
    #[must_use]
    pub fn start(period: Duration) -> Self {
        let now = Instant::now();
        Self { start: now, period, k: 0, started: now, stats: TimingStats::default() }
    }

    /// The period.
    #[must_use]
    pub fn period(&self) -> Duration {
        self.period
    }

    fn period_start(&self, k: u64) -> Instant {
        self.start + self.period.saturating_mul(u32::try_from(k).unwrap_or(u32::MAX))
    }

    /// The current period's deadline (the next period's start).
    #[must_use]
    pub fn deadline(&self) -> Instant {
        self.period_start(self.k + 1)
    }

    /// Records that the period's work is done (its command sent) now, then sleeps until the next
    /// period's start and records how late it woke.
    pub fn finish_period(&mut self) {
        let wake_at = self.end_period();
        let now = Instant::now();
        if wake_at > now {
            std::thread::sleep(wake_at - now);
        }
        self.begin_period(wake_at);
    }

    /// Records that the period's work is done now and returns when the next period starts (a
    /// missed deadline skips to the next one ahead). The caller waits until then, doing what it
    /// must meanwhile, and calls [`Schedule::begin_period`].
    pub fn end_period(&mut self) -> Instant {
        let done = Instant::now();
        self.stats.periods += 1;
        self.stats.compute_us.push((done - self.started).as_secs_f64() * 1e6);
        let mut next = self.k + 1;
        if done > self.period_start(next) {
            self.stats.misses += 1;
            while self.period_start(next) < done {
                next += 1;
            }
            self.stats.skipped += next - (self.k + 1);
        }
        self.k = next;
        self.period_start(next)
    }

    /// Records that the period due at `wake_at` starts now.
    pub fn begin_period(&mut self, wake_at: Instant) {
        let woke = Instant::now();
        self.stats.lateness_us.push(woke.saturating_duration_since(wake_at).as_secs_f64() * 1e6);
        self.started = woke;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The schedule does not drift: ten short periods end ten periods after the start, whatever
    /// each one's work took.
    #[test]
    fn deadlines_are_absolute() {
        let period = Duration::from_millis(10);
        let mut s = Schedule::start(period);
        let t0 = s.start;
        for k in 0..10 {
            std::thread::sleep(Duration::from_millis(if k % 2 == 0 { 6 } else { 1 }));
            s.finish_period();
        }
        let elapsed = s.started - t0;
        assert!(elapsed >= period * 10, "{elapsed:?}");
        assert_eq!((s.stats.periods, s.stats.misses), (10, 0));
        // An overrun is a miss, and the schedule skips to the next deadline ahead.
        std::thread::sleep(Duration::from_millis(25));
        s.finish_period();
        assert_eq!(s.stats.misses, 1);
        assert!(s.stats.skipped >= 1, "{:?}", s.stats.skipped);
        assert!(s.started >= t0 + period * 13);
    }
}
