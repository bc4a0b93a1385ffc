//! Simulated time: the clock of the bench's physical processes (the drives' motion, the
//! theodolites' positioning and measuring), which a controller can scale or pause while the
//! simulation runs. Communication timing (heartbeat periods, SDO answers, wire time) stays on the
//! tokio clock: the wire is real.
//!
//! Simulated time is piecewise linear in tokio time: from the last change of rate at tokio time
//! `real0` (simulated time `sim0`) it runs at `rate` (0 = paused). Under a paused tokio test
//! clock it is virtual too.

use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;

use tokio::sync::watch;
use tokio::time::Instant;

#[derive(Debug, Clone, Copy, PartialEq)]
struct Segment {
    real0: Instant,
    sim0: Duration,
    rate: f64,
}

impl Segment {
    fn sim_at(&self, real: Instant) -> Duration {
        let dt = real.saturating_duration_since(self.real0).as_secs_f64() * self.rate;
        self.sim0 + Duration::from_secs_f64(dt)
    }
}

/// A cloneable handle on one simulation's clock.
#[derive(Debug, Clone)]
pub struct SimClock {
    seg: Arc<Mutex<Segment>>,
    changed: watch::Sender<u64>,
}

impl Default for SimClock {
    fn default() -> Self {
        Self::new()
    }
}

/// A rate the clock cannot run at.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error(
    "a time rate must be a finite number from 0 (paused) to 1000, not {0}: use 0 to pause, 1 for the configured speed"
)]
pub struct BadRate(pub f64);

/// Whether the clock can run at `rate`: finite, from 0 (paused) to 1000.
pub fn check_rate(rate: f64) -> Result<(), BadRate> {
    if rate.is_finite() && (0.0..=1000.0).contains(&rate) {
        Ok(())
    } else {
        Err(BadRate(rate))
    }
}

impl SimClock {
    /// A clock at simulated time zero now, running at rate 1. Must be called inside a tokio
    /// runtime (it reads the tokio clock).
    pub fn new() -> Self {
        Self {
            seg: Arc::new(Mutex::new(Segment {
                real0: Instant::now(),
                sim0: Duration::ZERO,
                rate: 1.0,
            })),
            changed: watch::channel(0).0,
        }
    }

    fn seg(&self) -> Segment {
        *self.seg.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Simulated time now.
    pub fn now(&self) -> Duration {
        self.seg().sim_at(Instant::now())
    }

    /// Simulated time at tokio instant `real` (not before the last change of rate).
    pub fn at(&self, real: Instant) -> Duration {
        self.seg().sim_at(real)
    }

    /// The rate (simulated seconds per real second; 0 = paused).
    pub fn rate(&self) -> f64 {
        self.seg().rate
    }

    /// Whether simulated time stands still.
    pub fn paused(&self) -> bool {
        self.rate() == 0.0
    }

    /// Run at `rate` from now on (0 pauses).
    pub fn set_rate(&self, rate: f64) -> Result<(), BadRate> {
        check_rate(rate)?;
        {
            let mut s = self.seg.lock().unwrap_or_else(PoisonError::into_inner);
            let now = Instant::now();
            *s = Segment {
                real0: now,
                sim0: s.sim_at(now),
                rate,
            };
        }
        self.changed.send_modify(|n| *n += 1);
        Ok(())
    }

    /// The tokio instant at which simulated time reaches `sim`, at the present rate; `None`
    /// while paused (and `sim` is still ahead).
    pub fn real_at(&self, sim: Duration) -> Option<Instant> {
        let s = self.seg();
        if sim <= s.sim0 {
            return Some(s.real0);
        }
        (s.rate > 0.0)
            .then(|| s.real0 + Duration::from_secs_f64((sim - s.sim0).as_secs_f64() / s.rate))
    }

    /// Wait until simulated time reaches `sim`, following changes of rate (a pause holds the
    /// wait; a faster rate shortens it).
    pub async fn sleep_until(&self, sim: Duration) {
        let mut changed = self.changed.subscribe();
        loop {
            if self.now() >= sim {
                return;
            }
            match self.real_at(sim) {
                Some(deadline) => {
                    tokio::select! {
                        () = tokio::time::sleep_until(deadline) => {}
                        _ = changed.changed() => {}
                    }
                }
                None => {
                    let _ = changed.changed().await;
                }
            }
            // Guard against rounding leaving `now` a nanosecond short of `sim` at the deadline.
            if self.real_at(sim).is_some_and(|d| d <= Instant::now()) {
                return;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test(start_paused = true)]
    async fn scales_pauses_and_resumes() {
        let c = SimClock::new();
        tokio::time::sleep(Duration::from_secs(2)).await;
        assert_eq!(c.now(), Duration::from_secs(2));
        c.set_rate(0.5).unwrap();
        tokio::time::sleep(Duration::from_secs(2)).await;
        assert_eq!(c.now(), Duration::from_secs(3));
        c.set_rate(0.0).unwrap();
        assert!(c.paused());
        assert_eq!(c.real_at(Duration::from_secs(4)), None);
        tokio::time::sleep(Duration::from_secs(10)).await;
        assert_eq!(c.now(), Duration::from_secs(3));
        assert!(c.set_rate(-1.0).is_err());
        assert!(c.set_rate(f64::NAN).is_err());
        assert_eq!(c.rate(), 0.0, "a refused rate changes nothing");
    }

    #[tokio::test(start_paused = true)]
    async fn a_sleep_is_held_by_a_pause_and_follows_the_new_rate() {
        let c = SimClock::new();
        let t0 = Instant::now();
        let waiter = {
            let c = c.clone();
            tokio::spawn(async move {
                c.sleep_until(Duration::from_secs(4)).await;
                Instant::now()
            })
        };
        tokio::time::sleep(Duration::from_secs(1)).await;
        c.set_rate(0.0).unwrap();
        tokio::time::sleep(Duration::from_secs(5)).await;
        assert!(!waiter.is_finished());
        c.set_rate(3.0).unwrap();
        // 1 s simulated before the pause, 3 s left at rate 3: 1 s of real time after resuming.
        let woke = waiter.await.unwrap();
        assert_eq!(woke - t0, Duration::from_secs(7));
    }
}
