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
    /// Of those, the periods that began after their own deadline: the host woke the servo late,
    /// so the period was missed before its work started (a shared machine's scheduling, not the
    /// loop's compute).
    pub wakeup_misses: u64,
    /// Deadlines skipped after overruns.
    pub skipped: u64,
    /// Compute time of the periods (µs).
    pub compute_us: Quantiles,
    /// Wake-up lateness of the periods after their deadlines (µs).
    pub lateness_us: Quantiles,
}

/// The distribution of a non-negative quantity in bounded memory, for a served run of any
/// length: a histogram on a log scale, buckets 1 % wide from 10⁻³ to 10⁹ (in the quantity's
/// own unit: µs, ms), with the exact count, minimum and maximum. A quantile is its bucket's
/// geometric centre clamped to `[min, max]`, within 0.5 % of the sample quantile above 10⁻³;
/// values below (zero lateness, say) count in a bucket of their own, reported as the minimum.
/// 2779 counters, 22 KB, whatever the number of values (a `Vec` of every period's value
/// grew by 16 bytes a period: 70 MB a day at 50 Hz).
#[derive(Clone, Debug, PartialEq)]
pub struct Quantiles {
    /// `counts[0]`: values below `LOWEST`; `counts[i]`: `[LOWEST·RATIOⁱ⁻¹, LOWEST·RATIOⁱ)`.
    counts: Vec<u64>,
    n: u64,
    min: f64,
    max: f64,
}

impl Quantiles {
    const LOWEST: f64 = 1e-3;
    const HIGHEST: f64 = 1e9;
    const RATIO: f64 = 1.01;

    fn buckets() -> usize {
        ((Self::HIGHEST / Self::LOWEST).ln() / Self::RATIO.ln()).ceil() as usize + 1
    }

    /// Counts `value` (a NaN is not counted; beyond 10⁹ it is counted in the top bucket, and the
    /// maximum stays exact).
    pub fn record(&mut self, value: f64) {
        if value.is_nan() {
            return;
        }
        if self.counts.is_empty() {
            self.counts = vec![0; Self::buckets()];
        }
        let bucket = if value < Self::LOWEST {
            0
        } else {
            let i = ((value / Self::LOWEST).ln() / Self::RATIO.ln()).floor() as usize + 1;
            i.min(self.counts.len() - 1)
        };
        self.counts[bucket] += 1;
        self.min = if self.n == 0 { value } else { self.min.min(value) };
        self.max = if self.n == 0 { value } else { self.max.max(value) };
        self.n += 1;
    }

    /// How many values were counted.
    #[must_use]
    pub fn len(&self) -> u64 {
        self.n
    }

    /// Whether none was.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// The smallest value (NaN when empty).
    #[must_use]
    pub fn min(&self) -> f64 {
        if self.n == 0 { f64::NAN } else { self.min }
    }

    /// The largest value (NaN when empty).
    #[must_use]
    pub fn max(&self) -> f64 {
        if self.n == 0 { f64::NAN } else { self.max }
    }

    /// The `q` quantile (`q` in [0, 1]: the value of rank `round((n − 1)·q)` in sorted order, to
    /// its bucket's width); `q = 0` and `q = 1` are the exact minimum and maximum. NaN when
    /// empty.
    #[must_use]
    pub fn quantile(&self, q: f64) -> f64 {
        if self.n == 0 {
            return f64::NAN;
        }
        let q = q.clamp(0.0, 1.0);
        if q == 0.0 {
            return self.min;
        }
        if q == 1.0 {
            return self.max;
        }
        let rank = ((self.n - 1) as f64 * q).round() as u64;
        let mut below = 0;
        for (i, &c) in self.counts.iter().enumerate() {
            below += c;
            if below > rank {
                if i == 0 {
                    return self.min;
                }
                let centre = Self::LOWEST * Self::RATIO.powf(i as f64 - 0.5);
                return centre.clamp(self.min, self.max);
            }
        }
        self.max
    }

    /// `(median, p99, max)`.
    #[must_use]
    pub fn summary(&self) -> (f64, f64, f64) {
        (self.quantile(0.5), self.quantile(0.99), self.max())
    }
}

impl Default for Quantiles {
    fn default() -> Self {
        Self { counts: Vec::new(), n: 0, min: f64::NAN, max: f64::NAN }
    }
}

impl TimingStats {
    /// `(median, p99, max)` of the compute times (µs).
    #[must_use]
    pub fn compute(&self) -> (f64, f64, f64) {
        self.compute_us.summary()
    }

    /// `(median, p99, max)` of the wake-up lateness, the schedule's jitter (µs).
    #[must_use]
    pub fn jitter(&self) -> (f64, f64, f64) {
        self.lateness_us.summary()
    }

    /// One line for a report.
    #[must_use]
    pub fn summary(&self) -> String {
        let (c50, c99, cmax) = self.compute();
        let (j50, j99, jmax) = self.jitter();
        format!(
            "{} periods, {} deadline misses ({} after a late wake-up, {} skipped); compute \
             {c50:.0}/{c99:.0}/{cmax:.0} µs, wake-up lateness {j50:.0}/{j99:.0}/{jmax:.0} µs \
             (median/p99/max)",
            self.periods, self.misses, self.wakeup_misses, self.skipped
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
        self.stats.compute_us.record((done - self.started).as_secs_f64() * 1e6);
        let mut next = self.k + 1;
        if done > self.period_start(next) {
            self.stats.misses += 1;
            if self.started >= self.period_start(next) {
                self.stats.wakeup_misses += 1;
            }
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
        self.stats.lateness_us.record(woke.saturating_duration_since(wake_at).as_secs_f64() * 1e6);
        self.started = woke;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Against the exact sample quantiles of a spread of values (log-uniform over six decades, a
    /// few zeros): within the bucket's half-width, the ends exact, and the memory fixed by the
    /// range, not the number of values.
    #[test]
    fn quantiles_are_within_half_a_percent_in_bounded_memory() {
        let mut q = Quantiles::default();
        assert!(q.is_empty() && q.quantile(0.5).is_nan() && q.max().is_nan());
        // a deterministic spread: x_k = 10^(6·frac(k·φ) − 2), and five zeros
        let mut values: Vec<f64> = (0..20_000)
            .map(|k| 10f64.powf(6.0 * (f64::from(k) * 0.618_033_988_749_895).fract() - 2.0))
            .collect();
        values.extend([0.0; 5]);
        for &v in &values {
            q.record(v);
        }
        q.record(f64::NAN);
        let buckets = q.counts.len();
        values.sort_by(f64::total_cmp);
        assert_eq!(q.len(), values.len() as u64);
        for p in [0.001, 0.01, 0.1, 0.5, 0.9, 0.99, 0.999] {
            let exact = values[((values.len() - 1) as f64 * p).round() as usize];
            let got = q.quantile(p);
            assert!((got / exact - 1.0).abs() < 0.005, "q{p}: {got} vs {exact}");
        }
        assert_eq!((q.quantile(0.0), q.min()), (0.0, 0.0), "the zeros are the minimum");
        assert_eq!(q.quantile(1.0), values[values.len() - 1]);
        // a million more values, one beyond the range: no more memory, the maximum exact
        for k in 0..1_000_000 {
            q.record(f64::from(k % 1000));
        }
        q.record(5e12);
        assert_eq!((q.counts.len(), q.max()), (buckets, 5e12));
    }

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
        assert_eq!((s.stats.misses, s.stats.wakeup_misses), (1, 0), "the work overran: the loop's miss");
        assert!(s.stats.skipped >= 1, "{:?}", s.stats.skipped);
        assert!(s.started >= t0 + period * 13);
        // A period that begins after its own deadline (the host woke the servo 25 ms late) is
        // missed before its work starts: counted apart.
        let wake_at = s.end_period();
        std::thread::sleep(wake_at.saturating_duration_since(Instant::now()) + Duration::from_millis(25));
        s.begin_period(wake_at);
        s.end_period();
        assert_eq!((s.stats.misses, s.stats.wakeup_misses), (2, 1), "{}", s.stats.summary());
        assert!(s.stats.summary().contains("2 deadline misses (1 after a late wake-up,"));
    }
}
