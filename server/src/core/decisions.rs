//! How long an artificial herder takes to decide, measured inside the server: [`Timed`]
//! wraps a seat's target selector and times each `choose` with [`Instant`] (the world
//! calls it at every 0.25 s decision tick, inside the room's tick), and `plan`'s
//! off-tick thread times each plan ([`DecisionStats::record_plan`]). The times go into
//! bounded histograms per room and herder slot, shown in the room's health
//! ([`DecisionHealth`]).
//!
//! A call counts as a decision when it did the policy's work: every call of a heuristic
//! and of `plan` (whose on-tick work is a channel poll or a thread start), and, for a
//! learned policy, the calls that ran the network ([`TargetSelector::inferences`]; a
//! `corral-obs-v2` model keeps its target without inference between its events).

use corral_protocol::http::{DecisionHealth, PlanHealth};
use corral_sim::{Scene, TargetSelector};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Values below this are counted exactly (ns); above, each power of two is cut in this
/// many buckets (each at most 1/32 ≈ 3 % wide).
const SUB: u64 = 32;
const SUB_BITS: u32 = 5;
/// Buckets up to 2^32 ns (4.3 s); longer times fall in the last one (the worst is kept).
const BUCKETS: usize = (SUB + (32 - SUB_BITS as u64) * SUB) as usize;

/// A bounded histogram of durations (ns): 896 counters whatever the count.
#[derive(Clone, Debug)]
pub struct Histogram {
    counts: Vec<u32>,
    n: u64,
    max_ns: u64,
}

impl Default for Histogram {
    fn default() -> Self {
        Self { counts: vec![0; BUCKETS], n: 0, max_ns: 0 }
    }
}

fn bucket(ns: u64) -> usize {
    let ns = ns.min(u32::MAX as u64);
    if ns < SUB {
        return ns as usize;
    }
    let shift = (63 - ns.leading_zeros()) - SUB_BITS;
    (SUB + shift as u64 * SUB + ((ns >> shift) - SUB)) as usize
}

/// The exclusive upper edge of bucket `i`, ns.
fn upper_edge(i: usize) -> u64 {
    let i = i as u64;
    if i < SUB {
        return i + 1;
    }
    let (shift, sub) = ((i - SUB) / SUB, (i - SUB) % SUB);
    (SUB + sub + 1) << shift
}

impl Histogram {
    /// One duration.
    pub fn record(&mut self, d: Duration) {
        let ns = u64::try_from(d.as_nanos()).unwrap_or(u64::MAX);
        self.counts[bucket(ns)] += 1;
        self.n += 1;
        self.max_ns = self.max_ns.max(ns);
    }

    /// Durations recorded.
    pub fn count(&self) -> u64 {
        self.n
    }

    /// The `q` quantile, ns: the upper edge of its bucket (a bound, not an
    /// underestimate), never above the worst; 0 when empty.
    pub fn quantile_ns(&self, q: f64) -> u64 {
        if self.n == 0 {
            return 0;
        }
        let want = (q * self.n as f64).ceil().max(1.0) as u64;
        let mut seen = 0u64;
        for (i, &c) in self.counts.iter().enumerate() {
            seen += c as u64;
            if seen >= want {
                return upper_edge(i).min(self.max_ns);
            }
        }
        self.max_ns
    }

    /// The worst, ns.
    pub fn max_ns(&self) -> u64 {
        self.max_ns
    }
}

/// One artificial seat's decision times over a room's life (every trial).
#[derive(Clone, Debug, Default)]
pub struct DecisionStats {
    /// `choose` calls.
    calls: u64,
    /// Time of the calls that decided.
    decisions: Histogram,
    /// `plan`: each plan's duration on its own thread.
    plans: Option<Histogram>,
    /// `plan`: plans dropped at the deadline.
    missed: u64,
}

/// A seat's stats, shared by the room's health, the seat's selector and `plan`'s thread.
pub type SharedStats = Arc<Mutex<DecisionStats>>;

impl DecisionStats {
    /// A call of `choose` that took `d`; `decided`: it did the policy's work.
    pub fn record_call(&mut self, d: Duration, decided: bool) {
        self.calls += 1;
        if decided {
            self.decisions.record(d);
        }
    }

    /// A plan that took `d` on its thread (counted when it ends, answered in time or not).
    pub fn record_plan(&mut self, d: Duration) {
        self.plans.get_or_insert_with(Histogram::default).record(d);
    }

    /// A plan whose answer did not come within the deadline.
    pub fn plan_missed(&mut self) {
        self.missed += 1;
        self.plans.get_or_insert_with(Histogram::default);
    }

    /// The health's form.
    pub fn view(&self) -> DecisionHealth {
        let us = |ns: u64| ns as f64 / 1e3;
        let ms = |ns: u64| ns as f64 / 1e6;
        DecisionHealth {
            calls: self.calls,
            decisions: self.decisions.count(),
            p50_us: us(self.decisions.quantile_ns(0.5)),
            p99_us: us(self.decisions.quantile_ns(0.99)),
            max_us: us(self.decisions.max_ns()),
            plan: self.plans.as_ref().map(|p| PlanHealth {
                plans: p.count(),
                p50_ms: ms(p.quantile_ns(0.5)),
                p99_ms: ms(p.quantile_ns(0.99)),
                max_ms: ms(p.max_ns()),
                missed: self.missed,
            }),
        }
    }
}

/// A seat's selector, timed: each `choose` is measured around the inner selector and
/// recorded in the seat's [`SharedStats`] (locked after the call, never during it).
pub struct Timed {
    inner: Box<dyn TargetSelector>,
    stats: SharedStats,
}

impl Timed {
    /// Times `inner` into `stats`.
    pub fn new(inner: Box<dyn TargetSelector>, stats: SharedStats) -> Self {
        Self { inner, stats }
    }
}

impl TargetSelector for Timed {
    fn guarded(&self) -> bool {
        self.inner.guarded()
    }

    fn name(&self) -> String {
        self.inner.name()
    }

    fn choose(&mut self, scene: &Scene, current: Option<usize>) -> Option<usize> {
        let before = self.inner.inferences();
        let started = Instant::now();
        let choice = self.inner.choose(scene, current);
        let took = started.elapsed();
        // A selector that skips its work on some calls says so by its count.
        let decided = match (before, self.inner.inferences()) {
            (Some(a), Some(b)) => b != a,
            _ => true,
        };
        self.stats.lock().expect("decision stats").record_call(took, decided);
        choice
    }

    fn take_error(&mut self) -> Option<String> {
        self.inner.take_error()
    }

    fn inferences(&self) -> Option<u64> {
        self.inner.inferences()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buckets_are_contiguous_and_narrow() {
        // Every value falls in the bucket whose edges hold it; buckets follow each other.
        let mut last = 0;
        for ns in (0..5000).chain([65_535, 65_536, 1 << 20, (1 << 32) - 1]) {
            let i = bucket(ns);
            let lower = if i == 0 { 0 } else { upper_edge(i - 1) };
            assert!(lower <= ns && ns < upper_edge(i), "{ns} in bucket {i} [{lower}, {})", upper_edge(i));
            assert!(i >= last);
            last = i;
            assert!((upper_edge(i) - lower) as f64 <= (lower.max(1) as f64 / 32.0).max(1.0) + 1e-9, "{ns}");
        }
        assert_eq!(bucket(u64::MAX), BUCKETS - 1);
        assert_eq!(upper_edge(BUCKETS - 1), 1 << 32);
    }

    #[test]
    fn quantiles_bound_the_sample_within_three_percent() {
        let mut h = Histogram::default();
        assert_eq!(h.quantile_ns(0.99), 0);
        // 1..=1000 µs.
        for us in 1..=1000u64 {
            h.record(Duration::from_micros(us));
        }
        assert_eq!(h.count(), 1000);
        for (q, want) in [(0.5, 500_000.0), (0.99, 990_000.0)] {
            let got = h.quantile_ns(q) as f64;
            assert!(got >= want && got <= want * 1.035, "q{q}: {got}");
        }
        assert_eq!(h.max_ns(), 1_000_000);
        assert_eq!(h.quantile_ns(1.0), 1_000_000, "never above the worst");
    }

    /// A selector that runs its policy on every third call, like a v2 model between events.
    struct EveryThird(u64, u64);

    impl TargetSelector for EveryThird {
        fn name(&self) -> String {
            "every-third".into()
        }
        fn choose(&mut self, _: &Scene, current: Option<usize>) -> Option<usize> {
            self.0 += 1;
            if self.0 % 3 == 1 {
                self.1 += 1;
                std::thread::sleep(Duration::from_millis(2));
            }
            current
        }
        fn inferences(&self) -> Option<u64> {
            Some(self.1)
        }
    }

    #[test]
    fn only_the_calls_that_decided_are_timed() {
        let stats = SharedStats::default();
        let mut t = Timed::new(Box::new(EveryThird(0, 0)), stats.clone());
        let (herders, targets) = (Vec::new(), Vec::new());
        let scene =
            Scene { herders: &herders, targets: &targets, me: 0, tick: 0, cz_radius: 1.0, chasing: &[], controllers: &[] };
        for _ in 0..9 {
            assert_eq!(t.choose(&scene, Some(1)), Some(1));
        }
        let v = stats.lock().unwrap().view();
        assert_eq!((v.calls, v.decisions), (9, 3));
        // Only the sleeping calls: even the median is the 2 ms sleep.
        assert!(v.p50_us >= 2000.0 && v.p99_us <= v.max_us, "{v:?}");
        assert!(v.plan.is_none());
        stats.lock().unwrap().record_plan(Duration::from_millis(40));
        stats.lock().unwrap().plan_missed();
        let p = stats.lock().unwrap().view().plan.unwrap();
        assert_eq!((p.plans, p.missed), (1, 1));
        assert!(p.p50_ms >= 39.0 && p.p50_ms <= 40.0 && p.max_ms == 40.0, "{p:?}");
    }
}
