//! Per-room health: tick lateness (p50/p99/max), seats with RTT, clock offset and input
//! queue (starvations, skips, depth),
//! trials run, each artificial seat's decision times (`core::decisions`) — what `GET /api/rooms/{id}`, the bot and (later) the admin monitor show.

use crate::core::decisions::SharedStats;
use crate::core::rooms::{RoomSpec, SeatKind};
pub use corral_protocol::http::{Lateness, RoomHealthView, SeatHealth, TrialHealth};
use corral_protocol::{HerderKind, Phase};
use std::time::Duration;

/// Lateness histogram resolution and range: 50 µs buckets up to 200 ms.
const BUCKET_US: u64 = 50;
const BUCKETS: usize = 4000;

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
    lateness: Vec<u32>,
    lateness_max_us: u64,
    ticks: u64,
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
                    decisions: None,
                })
                .collect(),
            decisions: spec.seats.iter().map(|s| (*s != SeatKind::Human).then(SharedStats::default)).collect(),
            trials: Vec::new(),
            finished: false,
            end_reason: None,
            lateness: vec![0; BUCKETS],
            lateness_max_us: 0,
            ticks: 0,
        }
    }

    /// One tick ran `late` after its deadline.
    pub fn record_lateness(&mut self, late: Duration) {
        let us = late.as_micros() as u64;
        self.lateness[((us / BUCKET_US) as usize).min(BUCKETS - 1)] += 1;
        self.lateness_max_us = self.lateness_max_us.max(us);
        self.ticks += 1;
    }

    fn quantile_ms(&self, q: f64) -> f64 {
        if self.ticks == 0 {
            return 0.0;
        }
        let want = (q * self.ticks as f64).ceil().max(1.0) as u64;
        let mut seen = 0u64;
        for (i, &c) in self.lateness.iter().enumerate() {
            seen += c as u64;
            if seen >= want {
                // Upper edge of the bucket: a bound, not an underestimate.
                return ((i as u64 + 1) * BUCKET_US) as f64 / 1000.0;
            }
        }
        self.lateness_max_us as f64 / 1000.0
    }

    /// Where seat `h`'s selectors record their decision times (artificial seats).
    pub fn decision_stats(&self, h: usize) -> Option<SharedStats> {
        self.decisions.get(h).cloned().flatten()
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
    pub fn seat_inputs(&mut self, h: usize, starved: u64, skipped: u64, queue: usize) {
        if let Some(s) = self.seats.get_mut(h) {
            s.input_starved = starved;
            s.input_skipped = skipped;
            s.input_queue = queue;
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
                max_ms: self.lateness_max_us as f64 / 1000.0,
                ticks: self.ticks,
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
