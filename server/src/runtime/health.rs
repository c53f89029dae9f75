//! Per-room health: tick lateness (p50/p99/max), seats with RTT, clock offset and input
//! queue (starvations, skips, depth),
//! trials run, each artificial seat's decision times (`core::decisions`) — what `GET /api/rooms/{id}`, the bot and (later) the admin monitor show.

use crate::core::decisions::{Histogram, SharedStats};
use crate::core::rooms::{RoomSpec, SeatKind};
pub use corral_protocol::http::{Lateness, RoomHealthView, SeatHealth, TrialHealth};
use corral_protocol::{HerderKind, Phase};
use std::time::Duration;

/// The health of one room.
#[derive(Clone, Debug)]
pub struct RoomHealth {
    pub room_id: i64,
    pub kind: String,
    pub phase: Phase,
    pub trial_index: u32,
    pub n_trials: u32,
    pub seats: Vec<SeatHealth>,
    pub trials: Vec<TrialHealth>,
    pub finished: bool,
    /// Why the room finished (`all_trials_done`, `grace_expired`, `server_shutdown`).
    pub end_reason: Option<String>,
    /// Tick lateness: the bounded histogram of `core::decisions` (buckets ≤ 3 % wide,
    /// the worst kept exactly).
    lateness: Histogram,
    /// Per seat: an artificial seat's decision times (its selectors record into them).
    decisions: Vec<Option<SharedStats>>,
}

impl RoomHealth {
    /// Fresh health for a room about to start.
    pub fn new(room_id: i64, spec: &RoomSpec) -> Self {
        Self {
            room_id,
            kind: spec.kind.clone(),
            phase: Phase::Lobby,
            trial_index: 0,
            n_trials: spec.trials.len() as u32,
            seats: spec
                .seats
                .iter()
                .enumerate()
                .map(|(i, s)| SeatHealth {
                    herder: i as u32,
                    kind: if *s == SeatKind::Human { HerderKind::Human } else { HerderKind::Artificial },
                    connected: false,
                    joins: 0,
                    rtt_ms: None,
                    offset_ms: None,
                    input_starved: 0,
                    input_skipped: 0,
                    input_queue: 0,
                    input_lead_ms: None,
                    decisions: None,
                })
                .collect(),
            decisions: spec.seats.iter().map(|s| (*s != SeatKind::Human).then(SharedStats::default)).collect(),
            trials: Vec::new(),
            finished: false,
            end_reason: None,
            lateness: Histogram::default(),
        }
    }

    /// One tick ran `late` after its deadline.
    pub fn record_lateness(&mut self, late: Duration) {
        self.lateness.record(late);
    }

    /// The `q` quantile of tick lateness, ms: the upper edge of its bucket (a bound, not
    /// an underestimate), never above the worst.
    fn quantile_ms(&self, q: f64) -> f64 {
        self.lateness.quantile_ns(q) as f64 / 1e6
    }

    /// Where seat `h`'s selectors record their decision times (artificial seats).
    pub fn decision_stats(&self, h: usize) -> Option<SharedStats> {
        self.decisions.get(h).cloned().flatten()
    }

    /// Seat `h`'s participant was lost for good and an AA took the seat over: it shows as
    /// artificial from now on, its decisions timed like any AA's.
    pub fn seat_replaced_by_aa(&mut self, h: usize) {
        if let Some(s) = self.seats.get_mut(h) {
            s.kind = HerderKind::Artificial;
            s.connected = false;
        }
        if let Some(d) = self.decisions.get_mut(h) {
            *d = Some(SharedStats::default());
        }
    }

    /// A client joined seat `h`.
    pub fn seat_joined(&mut self, h: usize) {
        self.seats[h].connected = true;
        self.seats[h].joins += 1;
    }

    /// Seat `h`'s client left.
    pub fn seat_left(&mut self, h: usize) {
        self.seats[h].connected = false;
    }

    /// A timing sample of seat `h`'s client.
    pub fn sample(&mut self, h: usize, rtt_ms: f64, offset_ms: f64) {
        if let Some(s) = self.seats.get_mut(h) {
            s.rtt_ms = Some(rtt_ms);
            s.offset_ms = Some(offset_ms);
        }
    }

    /// Seat `h`'s input counters after a tick.
    pub fn seat_inputs(&mut self, h: usize, starved: u64, skipped: u64, queue: usize, lead_us: i32) {
        if let Some(s) = self.seats.get_mut(h) {
            s.input_starved = starved;
            s.input_skipped = skipped;
            s.input_queue = queue;
            s.input_lead_ms = (lead_us != corral_protocol::NO_LEAD).then(|| lead_us as f64 / 1000.0);
        }
    }

    /// A trial ended.
    pub fn trial_ended(&mut self, trial_id: i64, outcome: &str, ticks: u64) {
        self.trials.push(TrialHealth { trial_id, outcome: outcome.into(), ticks });
    }

    /// The JSON form (`GET /api/rooms`, the admin's monitor).
    pub fn view(&self) -> RoomHealthView {
        RoomHealthView {
            room_id: self.room_id,
            kind: self.kind.clone(),
            phase: self.phase,
            trial_index: self.trial_index,
            n_trials: self.n_trials,
            finished: self.finished,
            end_reason: self.end_reason.clone(),
            lateness: Lateness {
                p50_ms: self.quantile_ms(0.5),
                p99_ms: self.quantile_ms(0.99),
                max_ms: self.lateness.max_ns() as f64 / 1e6,
                ticks: self.lateness.count(),
            },
            seats: self
                .seats
                .iter()
                .zip(&self.decisions)
                .map(|(s, d)| SeatHealth { decisions: d.as_ref().map(|d| d.lock().expect("decision stats").view()), ..s.clone() })
                .collect(),
            trials: self.trials.clone(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::rooms::{RoomDefaults, demo_spec};

    #[test]
    fn lateness_quantiles_bound_the_ticks_and_keep_the_worst() {
        let mut h = RoomHealth::new(1, &demo_spec(RoomDefaults { grace_s: 30.0, idle_s: 60.0 }));
        assert_eq!((h.view().lateness.p99_ms, h.view().lateness.ticks), (0.0, 0));
        for _ in 0..98 {
            h.record_lateness(Duration::from_micros(300));
        }
        h.record_lateness(Duration::from_millis(12));
        h.record_lateness(Duration::from_secs(9)); // past the histogram's range: the worst is still exact
        let l = h.view().lateness;
        assert_eq!(l.ticks, 100);
        assert!(l.p50_ms >= 0.3 && l.p50_ms <= 0.3 * 1.04, "{l:?}");
        assert!(l.p99_ms >= 12.0 && l.p99_ms <= 12.0 * 1.04, "{l:?}");
        assert_eq!(l.max_ms, 9000.0);
    }
}
