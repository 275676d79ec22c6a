//! The progress line of long commands (eval, generate, train): a bar, the count, the elapsed
//! time and an estimate of what is left, redrawn in place on stderr when it is a terminal,
//! silent otherwise (logs, `--json`). One type for every command; safe to tick from the
//! episode runner's worker threads.

use std::io::IsTerminal;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

const WIDTH: usize = 30;

/// A progress line over `total` units (episodes, optimiser steps).
pub struct Progress {
    total: usize,
    unit: &'static str,
    done: AtomicUsize,
    /// Units done without this run's work (resumed): not counted in the time per unit.
    skipped: AtomicUsize,
    /// Whether [`Self::set`] has been called (its first call sets `skipped`).
    #[cfg_attr(not(feature = "policy"), allow(dead_code))]
    set_before: std::sync::atomic::AtomicBool,
    show: bool,
    started: Instant,
    /// Serialises the redraws of concurrent ticks; true once the full line has been drawn
    /// (and its newline printed), after which nothing is redrawn.
    line: Mutex<bool>,
}

impl Progress {
    /// A line over `total` `unit`s, shown only when stderr is a terminal and `quiet` is false.
    pub fn new(total: usize, unit: &'static str, quiet: bool) -> Self {
        Self::with_display(total, unit, std::io::stderr().is_terminal() && !quiet)
    }

    fn with_display(total: usize, unit: &'static str, show: bool) -> Self {
        Self {
            total,
            unit,
            done: AtomicUsize::new(0),
            skipped: AtomicUsize::new(0),
            set_before: std::sync::atomic::AtomicBool::new(false),
            show,
            started: Instant::now(),
            line: Mutex::new(false),
        }
    }

    /// One more unit done; `label` says what (a split name, a loss).
    pub fn tick(&self, label: &str) {
        self.done.fetch_add(1, Ordering::Relaxed);
        self.draw(label);
    }

    /// One more unit that was already done (a resumed episode): counted, not timed.
    pub fn skip(&self) {
        self.skipped.fetch_add(1, Ordering::Relaxed);
        self.done.fetch_add(1, Ordering::Relaxed);
        self.draw("resumed");
    }

    /// `done` units done in all. The first call's count less one is taken as done before this
    /// run (a resumed training run's first step is past 0).
    #[cfg_attr(not(feature = "policy"), allow(dead_code))]
    pub fn set(&self, done: usize, label: &str) {
        if !self.set_before.swap(true, Ordering::Relaxed) {
            self.skipped
                .store(done.saturating_sub(1), Ordering::Relaxed);
        }
        self.done.store(done, Ordering::Relaxed);
        self.draw(label);
    }

    /// Redraws the line with the count as it is now, read under the lock, so concurrent ticks
    /// never draw an older count over a newer one.
    fn draw(&self, label: &str) {
        if !self.show {
            return;
        }
        let Ok(mut finished) = self.line.lock() else {
            return;
        };
        if *finished {
            return;
        }
        let done = self.done.load(Ordering::Relaxed);
        let skipped = self.skipped.load(Ordering::Relaxed);
        eprint!(
            "\r{}   ",
            self.render(done, skipped, label, self.started.elapsed())
        );
        if done >= self.total {
            eprintln!();
            *finished = true;
        }
    }

    /// The line for `done` units (`skipped` of them not this run's work) after `elapsed`: the
    /// estimate of what is left is this run's mean time per unit times the units left.
    fn render(&self, done: usize, skipped: usize, label: &str, elapsed: Duration) -> String {
        let total = self.total.max(1);
        let filled = (done.min(total) * WIDTH) / total;
        let worked = done.saturating_sub(skipped);
        let left = if worked == 0 {
            "?".to_string()
        } else {
            clock(elapsed.mul_f64(total.saturating_sub(done) as f64 / worked as f64))
        };
        let label = if label.is_empty() {
            String::new()
        } else {
            format!(" ({label})")
        };
        format!(
            "[{}{}] {done}/{} {}{label}, {} elapsed, {left} left",
            "=".repeat(filled),
            " ".repeat(WIDTH - filled),
            self.total,
            self.unit,
            clock(elapsed),
        )
    }
}

impl Drop for Progress {
    /// A line left short of its total (an error stopped the work) still ends with a newline,
    /// so what is printed next starts on a line of its own.
    fn drop(&mut self) {
        let drawn = self.show && self.done.load(Ordering::Relaxed) > 0;
        if drawn && self.line.lock().is_ok_and(|f| !*f) {
            eprintln!();
        }
    }
}

/// `h:mm:ss`, or `m:ss` under an hour.
fn clock(d: Duration) -> String {
    let s = d.as_secs();
    if s >= 3600 {
        format!("{}:{:02}:{:02}", s / 3600, s / 60 % 60, s % 60)
    } else {
        format!("{}:{:02}", s / 60, s % 60)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_line_shows_the_bar_the_count_and_the_time_left() {
        let p = Progress::with_display(40, "episodes", false);
        let line = p.render(10, 0, "seen_0", Duration::from_secs(30));
        // A quarter done in 30 s: 90 s left.
        assert_eq!(
            line,
            format!(
                "[{}{}] 10/40 episodes (seen_0), 0:30 elapsed, 1:30 left",
                "=".repeat(7),
                " ".repeat(23)
            )
        );
        let start = p.render(0, 0, "", Duration::ZERO);
        assert!(
            start.ends_with("0/40 episodes, 0:00 elapsed, ? left"),
            "{start}"
        );
        let end = p.render(40, 0, "", Duration::from_secs(3725));
        assert!(
            end.starts_with(&format!("[{}]", "=".repeat(WIDTH))),
            "{end}"
        );
        assert!(end.ends_with("1:02:05 elapsed, 0:00 left"), "{end}");
        // More done than the total (a miscounted resume) neither panics nor overflows the bar.
        assert!(
            p.render(50, 0, "", Duration::from_secs(1))
                .starts_with(&format!("[{}]", "=".repeat(WIDTH)))
        );
        // 20 resumed and 10 run in 60 s: 6 s each, 10 left, 60 s.
        let resumed = p.render(30, 20, "", Duration::from_secs(60));
        assert!(resumed.ends_with("1:00 elapsed, 1:00 left"), "{resumed}");
        // Only resumed so far: no estimate yet.
        assert!(
            p.render(20, 20, "", Duration::from_secs(1))
                .ends_with("? left")
        );
    }

    #[test]
    fn ticks_count_across_threads() {
        let p = Progress::with_display(100, "episodes", false);
        std::thread::scope(|s| {
            for _ in 0..4 {
                s.spawn(|| {
                    for _ in 0..25 {
                        p.tick("");
                    }
                });
            }
        });
        assert_eq!(p.done.load(Ordering::Relaxed), 100);
        // The first `set` of a resumed run takes what came before as skipped.
        let t = Progress::with_display(1000, "steps", false);
        t.set(401, "");
        t.set(402, "");
        assert_eq!(t.skipped.load(Ordering::Relaxed), 400);
    }
}
