//! The control loop's clock: a dedicated OS thread ticking at a fixed rate against absolute
//! deadlines (no drift), and allocation-free statistics of its period error and overruns.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Width of a histogram bucket, µs.
const BUCKET_US: u64 = 10;
/// Buckets: 0 … 100 ms of period error; larger errors land in the last.
const BUCKETS: usize = 10_000;

/// Period error `|actual − nominal|` and overrun statistics.
#[derive(Clone, Debug)]
pub struct TimingStats {
    histogram: Box<[u32; BUCKETS]>,
    ticks: u64,
    max_error_us: u64,
    sum_error_us: u64,
    overruns: u64,
}

impl Default for TimingStats {
    fn default() -> Self {
        Self {
            histogram: Box::new([0; BUCKETS]),
            ticks: 0,
            max_error_us: 0,
            sum_error_us: 0,
            overruns: 0,
        }
    }
}

/// The upper bounds of [`PeriodErrorHistogram`]'s buckets, µs (each a multiple of the 10 µs
/// bucket width, so that the counts are exact).
pub const PERIOD_ERROR_BOUNDS_US: [u64; 10] = [10, 20, 50, 100, 200, 500, 1000, 2000, 5000, 10_000];

/// The period error's distribution since the loop began, as a Prometheus histogram has it:
/// how many periods erred by at most each bound of [`PERIOD_ERROR_BOUNDS_US`] (cumulative),
/// how many in all and their sum.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PeriodErrorHistogram {
    /// Periods with an error under `PERIOD_ERROR_BOUNDS_US[i]` (whole µs).
    pub at_most: [u64; PERIOD_ERROR_BOUNDS_US.len()],
    /// Periods measured.
    pub count: u64,
    /// Their errors' sum, µs.
    pub sum_us: u64,
}

/// A summary of [`TimingStats`].
#[derive(
    Clone,
    Copy,
    Debug,
    Default,
    PartialEq,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
pub struct TimingSummary {
    /// Periods measured.
    pub ticks: u64,
    /// Median period error, µs (to the 10 µs bucket above).
    pub period_error_p50_us: u64,
    /// 99th percentile, µs (likewise).
    pub period_error_p99_us: u64,
    /// Largest, µs (exact).
    pub period_error_max_us: u64,
    /// Ticks whose work outlasted the period.
    pub overruns: u64,
}

impl TimingStats {
    /// Records one period: how long it actually was and whether its work overran.
    pub fn record(&mut self, period: Duration, nominal: Duration, overran: bool) {
        let error_us = period.abs_diff(nominal).as_micros() as u64;
        let bucket = ((error_us / BUCKET_US) as usize).min(BUCKETS - 1);
        self.histogram[bucket] = self.histogram[bucket].saturating_add(1);
        self.ticks += 1;
        self.max_error_us = self.max_error_us.max(error_us);
        self.sum_error_us = self.sum_error_us.saturating_add(error_us);
        self.overruns += u64::from(overran);
    }

    /// The cumulative histogram at [`PERIOD_ERROR_BOUNDS_US`]: one pass over the first 10 ms
    /// of buckets, allocation-free. A period of error `e` (whole µs) sits in bucket
    /// `⌊e / 10 µs⌋`, so the buckets below `b / 10 µs` hold exactly the errors under `b`.
    pub fn histogram(&self) -> PeriodErrorHistogram {
        let mut at_most = [0u64; PERIOD_ERROR_BOUNDS_US.len()];
        let mut seen = 0u64;
        let mut bucket = 0usize;
        for (i, bound) in PERIOD_ERROR_BOUNDS_US.iter().enumerate() {
            let end = ((bound / BUCKET_US) as usize).min(BUCKETS);
            while bucket < end {
                seen += u64::from(self.histogram[bucket]);
                bucket += 1;
            }
            at_most[i] = seen;
        }
        PeriodErrorHistogram {
            at_most,
            count: self.ticks,
            sum_us: self.sum_error_us,
        }
    }

    fn percentile_us(&self, p: f64) -> u64 {
        if self.ticks == 0 {
            return 0;
        }
        let rank = ((p * self.ticks as f64).ceil() as u64).max(1);
        let mut seen = 0u64;
        for (i, count) in self.histogram.iter().enumerate() {
            seen += u64::from(*count);
            if seen >= rank {
                return ((i as u64 + 1) * BUCKET_US).min(self.max_error_us.max(BUCKET_US));
            }
        }
        self.max_error_us
    }

    /// Makes `self` a copy of `other` without allocating (a mark to measure a window from).
    pub fn copy_from(&mut self, other: &TimingStats) {
        self.histogram.copy_from_slice(&other.histogram[..]);
        self.ticks = other.ticks;
        self.max_error_us = other.max_error_us;
        self.sum_error_us = other.sum_error_us;
        self.overruns = other.overruns;
    }

    /// The summary of the periods recorded since `mark` (an earlier copy of these statistics);
    /// the window's largest error is given to its 10 µs bucket. Allocation-free.
    pub fn summary_since(&self, mark: &TimingStats) -> TimingSummary {
        let ticks = self.ticks.saturating_sub(mark.ticks);
        let count = |i: usize| u64::from(self.histogram[i].saturating_sub(mark.histogram[i]));
        let highest = (0..BUCKETS).rev().find(|&i| count(i) > 0);
        let max_us = highest.map_or(0, |i| {
            if i == BUCKETS - 1 {
                self.max_error_us
            } else {
                (i as u64 + 1) * BUCKET_US
            }
        });
        let percentile = |p: f64| {
            if ticks == 0 {
                return 0;
            }
            let rank = ((p * ticks as f64).ceil() as u64).max(1);
            let mut seen = 0u64;
            for i in 0..BUCKETS {
                seen += count(i);
                if seen >= rank {
                    return ((i as u64 + 1) * BUCKET_US).min(max_us.max(BUCKET_US));
                }
            }
            max_us
        };
        TimingSummary {
            ticks,
            period_error_p50_us: percentile(0.5),
            period_error_p99_us: percentile(0.99),
            period_error_max_us: max_us,
            overruns: self.overruns.saturating_sub(mark.overruns),
        }
    }

    /// The summary.
    pub fn summary(&self) -> TimingSummary {
        TimingSummary {
            ticks: self.ticks,
            period_error_p50_us: self.percentile_us(0.5),
            period_error_p99_us: self.percentile_us(0.99),
            period_error_max_us: self.max_error_us,
            overruns: self.overruns,
        }
    }
}

/// Runs `tick(k, stats so far)` every `period` on the calling thread until `stop` is set or
/// `tick` returns `false`, sleeping to absolute deadlines `start + k·period` (a late tick does not shift the
/// ones after it; ticks more than a period late are skipped and counted as overruns). Returns
/// the timing statistics.
pub fn run_fixed_rate(
    period: Duration,
    stop: &Arc<AtomicBool>,
    mut tick: impl FnMut(u64, &TimingStats) -> bool,
) -> TimingStats {
    let mut stats = TimingStats::default();
    let start = Instant::now();
    let mut k: u64 = 0;
    let mut previous = start;
    while !stop.load(Ordering::Relaxed) {
        let now = Instant::now();
        if k > 0 {
            stats.record(now - previous, period, false);
        }
        previous = now;
        if !tick(k, &stats) {
            break;
        }
        k += 1;
        let mut deadline = start + period.mul_f64(k as f64);
        let done = Instant::now();
        if done > deadline {
            // The work overran: skip the deadlines already missed.
            let behind = (done - deadline).as_secs_f64() / period.as_secs_f64();
            let skipped = behind.floor() as u64;
            stats.overruns += 1;
            k += skipped;
            deadline = start + period.mul_f64(k as f64);
        }
        if let Some(wait) = deadline.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
    }
    stats
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, reason = "test code")]
    use super::*;

    #[test]
    fn the_histogram_counts_each_period_under_every_bound_above_it() {
        let nominal = Duration::from_millis(1);
        let mut stats = TimingStats::default();
        for error_us in [0, 9, 10, 49, 150, 999, 20_000] {
            stats.record(nominal + Duration::from_micros(error_us), nominal, false);
        }
        let h = stats.histogram();
        assert_eq!(h.count, 7);
        assert_eq!(h.sum_us, 9 + 10 + 49 + 150 + 999 + 20_000);
        // Under 10, 20, 50, 100, 200, 500, 1000, 2000, 5000, 10000 µs.
        assert_eq!(h.at_most, [2, 3, 4, 4, 5, 5, 6, 6, 6, 6]);
    }

    #[test]
    fn a_window_counts_only_the_periods_since_its_mark() {
        let nominal = Duration::from_millis(1);
        let mut stats = TimingStats::default();
        for _ in 0..1000 {
            stats.record(nominal + Duration::from_micros(500), nominal, true);
        }
        let mut mark = TimingStats::default();
        mark.copy_from(&stats);
        for _ in 0..100 {
            stats.record(nominal + Duration::from_micros(15), nominal, false);
        }
        let recent = stats.summary_since(&mark);
        assert_eq!(recent.ticks, 100);
        assert_eq!(recent.overruns, 0);
        assert_eq!(recent.period_error_p99_us, 20);
        assert_eq!(recent.period_error_max_us, 20);
        let lifetime = stats.summary();
        assert_eq!(lifetime.period_error_p50_us, 500);
        assert_eq!(lifetime.overruns, 1000);
        assert_eq!(stats.summary_since(&stats.clone()).ticks, 0);
    }

    #[test]
    fn percentiles_come_from_the_histogram() {
        let mut s = TimingStats::default();
        let nominal = Duration::from_millis(1);
        for k in 0..1000u64 {
            let error = if k < 990 { 5 } else { 500 };
            s.record(nominal + Duration::from_micros(error), nominal, k == 999);
        }
        let summary = s.summary();
        assert_eq!(summary.ticks, 1000);
        assert_eq!(summary.period_error_p50_us, 10);
        assert_eq!(summary.period_error_p99_us, 10);
        assert_eq!(summary.period_error_max_us, 500);
        assert_eq!(summary.overruns, 1);
        s.record(nominal * 300, nominal, true);
        assert_eq!(s.summary().period_error_max_us, 299_000);
    }
}
