//! The fixed-rate loop keeps to absolute deadlines: no drift over many ticks, a slow tick is
//! an overrun whose missed deadlines are skipped, and the ticks after it are back on the grid.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    reason = "test code: a panic is the failure report"
)]

use hydrotwin::session::timing::run_fixed_rate;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

#[test]
fn ticks_stay_on_the_grid_through_an_overrun() {
    let stop = Arc::new(AtomicBool::new(false));
    let period = Duration::from_millis(2);
    let start = Instant::now();
    let mut seen: Vec<(u64, Duration)> = Vec::new();
    // The first tick from index 50 on is slow (on a loaded machine an earlier overrun may
    // already have skipped index 50 itself).
    let mut slow = None;
    let stats = run_fixed_rate(period, &stop, |k, _| {
        seen.push((k, start.elapsed()));
        if k >= 50 && slow.is_none() {
            slow = Some(k);
            std::thread::sleep(Duration::from_millis(9)); // four and a half periods
        }
        k < 300
    });
    let summary = stats.summary();
    assert!(summary.overruns >= 1, "{summary:?}");
    // After the slow tick the index jumps past the missed deadlines…
    let slow = slow.unwrap();
    let after = seen.iter().position(|(k, _)| *k > slow).unwrap();
    assert!(
        seen[after].0 >= slow + 4,
        "tick {slow} was slow, the next was {}",
        seen[after].0
    );
    // …and every tick runs at (not before) its deadline start + k·period, without drift.
    for (k, at) in &seen {
        assert!(
            *at + Duration::from_micros(200) >= period * (*k as u32),
            "tick {k} early at {at:?}"
        );
    }
    // The loop ends at the first tick from 300 on (an overrun may skip 300 itself).
    let (last_k, last_at) = *seen.last().unwrap();
    assert!((300..310).contains(&last_k), "ended at tick {last_k}");
    let lag = last_at.saturating_sub(period * last_k as u32);
    assert!(
        lag < Duration::from_millis(50),
        "tick {last_k} at {last_at:?}: {lag:?} late"
    );
}

#[test]
fn the_stop_flag_ends_the_loop_from_another_thread() {
    let stop = Arc::new(AtomicBool::new(false));
    let flag = Arc::clone(&stop);
    let worker = std::thread::spawn(move || {
        run_fixed_rate(Duration::from_millis(1), &flag, |_, _| true).summary()
    });
    std::thread::sleep(Duration::from_millis(100));
    stop.store(true, Ordering::Relaxed);
    let summary = worker.join().unwrap();
    assert!(summary.ticks > 10, "{summary:?}");
}
