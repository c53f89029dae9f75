//! The server's 50 Hz beat. One OS thread sleeps with the kernel's high-resolution
//! timers to each deadline `start + k * 20 ms` (counted, never accumulated) and
//! publishes `k`; every room ticks on that beat. Tokio's own timer rounds to whole
//! milliseconds, which alone would make ticks 0–2 ms late.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use tokio::sync::watch;

/// Microseconds per tick ([`corral_sim::TICK_US`]).
pub const TICK_US: u64 = corral_sim::TICK_US;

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

/// Asks the kernel to run the calling tick thread ahead of socket and SQLite work:
/// real-time round-robin at a low priority when allowed (the thread does well under a
/// millisecond of work per 20 ms beat, so it cannot starve anything), else nice -10,
/// else nothing (noted once in the log). Tick threads wake 50 times a second and must
/// not wait a scheduler slice behind busy threads.
pub fn raise_priority() {
    #[cfg(target_os = "linux")]
    {
        // SAFETY: these calls change only the calling thread's scheduling attributes.
        let how = unsafe {
            let param = libc::sched_param { sched_priority: 10 };
            if libc::sched_setscheduler(0, libc::SCHED_RR, &param) == 0 {
                "real-time (SCHED_RR 10)"
            } else {
                let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
                if libc::setpriority(libc::PRIO_PROCESS, tid, -10) == 0 {
                    "nice -10"
                } else {
                    "normal (no permission to raise it)"
                }
            }
        };
        static NOTED: std::sync::Once = std::sync::Once::new();
        NOTED.call_once(|| tracing::info!("tick threads run at {how} priority"));
    }
}
