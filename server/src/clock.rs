//! The server's 50 Hz beat. One OS thread sleeps with the kernel's high-resolution
//! timers to each deadline `start + k * 20 ms` (counted, never accumulated) and
//! publishes `k`; every room ticks on that beat. Tokio's own timer rounds to whole
//! milliseconds, which alone would make ticks 0–2 ms late.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use tokio::sync::watch;

/// Microseconds per tick.
pub const TICK_US: u64 = 20_000;

/// A handle on the beat.
#[derive(Clone)]
pub struct Clock {
    /// Beat 0.
    pub start: Instant,
    /// The latest beat.
    pub beats: watch::Receiver<u64>,
    stop: Arc<AtomicBool>,
}

impl Clock {
    /// Starts the beat thread.
    pub fn start() -> Self {
        let start = Instant::now();
        let (tx, rx) = watch::channel(0u64);
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        std::thread::Builder::new()
            .name("corral-clock".into())
            .spawn(move || {
                raise_priority();
                let mut k: u64 = 0;
                while !flag.load(Ordering::Relaxed) {
                    k += 1;
                    let deadline = start + Duration::from_micros(TICK_US * k);
                    let now = Instant::now();
                    if deadline > now {
                        std::thread::sleep(deadline - now);
                    }
                    if tx.send(k).is_err() {
                        break;
                    }
                }
            })
            .expect("spawn the clock thread");
        Self { start, beats: rx, stop }
    }

    /// The deadline of beat `k`.
    pub fn deadline(&self, k: u64) -> Instant {
        self.start + Duration::from_micros(TICK_US * k)
    }

    /// Stops the beat thread.
    pub fn stop(&self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

/// Asks the kernel to favour the calling thread (nice -10): tick threads wake 50 times a
/// second and must not wait behind socket and SQLite work for a scheduler slice. Without
/// the privilege (CAP_SYS_NICE) this does nothing, once noted in the log.
pub fn raise_priority() {
    #[cfg(target_os = "linux")]
    {
        // SAFETY: gettid and setpriority on the calling thread have no memory effects.
        let ok = unsafe {
            let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
            libc::setpriority(libc::PRIO_PROCESS, tid, -10) == 0
        };
        static NOTED: std::sync::Once = std::sync::Once::new();
        if !ok {
            NOTED.call_once(|| tracing::info!("tick threads run at normal priority (no permission to raise it)"));
        }
    }
}
