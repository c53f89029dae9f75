//! A seat's inputs: a small queue the room consumes exactly one input per tick from, so
//! that the ack of a snapshot names the input that tick applied and a client replaying
//! its inputs after the ack reproduces the room exactly (at any frame rate: a burst of
//! inputs is spread over as many ticks, not collapsed into the newest).
//!
//! - An empty queue at a tick (the next input is late) repeats the input applied last
//!   (held keys stay held until the next input, as they always have): a *starvation*,
//!   counted once an input of the trial has been applied. A client that goes silent
//!   is cut by the pong deadline (`ws.rs`), which releases its keys.
//! - A queue longer than [`INPUT_QUEUE_BOUND`] after a tick drops its oldest inputs down
//!   to the bound: a *skip* (input delay stays bounded after a stall's burst).
//! - Sequence numbers increase for the room's life, across reconnects (a new connection
//!   is told [`SeatInputs::next_seq`]); anything not newer than the last one is dropped.
//! - Each input keeps when it reached the room; the *lead* of the input a tick applies
//!   (the tick's beat minus its arrival, [`SeatInputs::lead_us`]) goes to the client in
//!   the snapshot, which steers its input clock's phase by it: inputs arrive just before
//!   their tick, not a queue's depth of ticks early (docs/netcode.md).

use corral_protocol::NO_LEAD;
use corral_sim::HumanInput;
use std::collections::VecDeque;
use std::time::Instant;

/// Inputs that may wait after a tick; more are skipped (oldest first). 12 ticks = 240 ms:
/// above what a 20 fps client's bursts plus 150 ms ± 20 ms of jitter queue, below what a
/// stall's burst would add for long.
pub const INPUT_QUEUE_BOUND: usize = 12;

/// Inputs a queue holds at most between ticks (a client sending into a paused room):
/// arrivals beyond it push the oldest out (counted as skips).
pub const INPUT_QUEUE_CAP: usize = 64;

/// One seat's queue, what it applied last, and its counters.
#[derive(Clone, Debug)]
pub struct SeatInputs {
    /// Inputs received and not yet applied, in `seq` order, with when they arrived.
    queue: VecDeque<(u32, HumanInput, Instant)>,
    /// Highest `seq` accepted, for the room's life (a reconnect continues from it).
    last_seq: u32,
    /// The input applied at the latest tick.
    current: HumanInput,
    /// Its `seq` (0: none yet this trial).
    ack: u32,
    /// Ticks in a row `current` has been repeated for.
    repeats: u32,
    /// The lead of the input applied at the latest tick, µs ([`NO_LEAD`]: none applied).
    lead_us: i32,
    /// Ticks that found the queue empty after the seat's first input of the trial.
    pub starved: u64,
    /// Inputs dropped unapplied (queue over its bound or cap).
    pub skipped: u64,
}

impl SeatInputs {
    /// A seat that will start from `initial` (keys released, the condition's heading).
    pub fn new(initial: HumanInput) -> Self {
        Self {
            queue: VecDeque::new(),
            last_seq: 0,
            current: initial,
            ack: 0,
            repeats: 0,
            lead_us: NO_LEAD,
            starved: 0,
            skipped: 0,
        }
    }

    /// A client's input that reached the room `at`: queued if it is newer than every input
    /// before and its yaw is finite (only the four movement bits are kept). Returns whether
    /// it was queued.
    pub fn push(&mut self, seq: u32, keys: u8, yaw: f64, at: Instant) -> bool {
        if seq <= self.last_seq || !yaw.is_finite() {
            return false;
        }
        self.last_seq = seq;
        if self.queue.len() >= INPUT_QUEUE_CAP {
            self.queue.pop_front();
            self.skipped += 1;
        }
        self.queue.push_back((seq, HumanInput { keys: keys & 0x0f, yaw }, at));
        true
    }

    /// The input for the tick of the beat due at `beat`: the next queued one, or (queue
    /// empty) the last one again. Returns it with the number of inputs skipped at this tick.
    pub fn next_tick(&mut self, beat: Instant) -> (HumanInput, u64) {
        let mut skipped = 0;
        while self.queue.len() > INPUT_QUEUE_BOUND + 1 {
            self.queue.pop_front();
            skipped += 1;
        }
        self.skipped += skipped;
        match self.queue.pop_front() {
            Some((seq, input, at)) => {
                self.current = input;
                self.ack = seq;
                self.repeats = 0;
                self.lead_us = lead_us(beat, at);
            }
            None => {
                self.lead_us = NO_LEAD;
                if self.ack > 0 {
                    self.starved += 1;
                    self.repeats += 1;
                }
            }
        }
        (self.current, skipped)
    }

    /// Whether the last [`Self::next_tick`] found the queue empty after an input (a
    /// starvation), for the metrics.
    pub fn was_starved(&self) -> bool {
        self.repeats > 0
    }

    /// A new trial: nothing queued, nothing applied, the trial's starting input. The
    /// sequence continues.
    pub fn reset_trial(&mut self, initial: HumanInput) {
        self.queue.clear();
        self.current = initial;
        self.ack = 0;
        self.repeats = 0;
        self.lead_us = NO_LEAD;
    }

    /// The seat's client left: what it queued is dropped and its keys released.
    pub fn release(&mut self) {
        self.queue.clear();
        self.current.keys = 0;
        self.repeats = 0;
        self.lead_us = NO_LEAD;
    }

    /// `seq` of the input applied at the latest tick (0: none yet this trial).
    pub fn ack(&self) -> u32 {
        self.ack
    }

    /// How long before its tick's beat the input applied at the latest tick arrived, µs
    /// (negative: after the beat, before the room read its commands), or [`NO_LEAD`] when
    /// that tick applied none.
    pub fn lead_us(&self) -> i32 {
        self.lead_us
    }

    /// Inputs waiting.
    pub fn depth(&self) -> usize {
        self.queue.len()
    }

    /// The `seq` a new connection of this seat starts at.
    pub fn next_seq(&self) -> u32 {
        self.last_seq.saturating_add(1)
    }

    /// The input applied at the latest tick.
    pub fn current(&self) -> HumanInput {
        self.current
    }
}

/// `beat − at` in whole microseconds, signed, saturating short of [`NO_LEAD`].
fn lead_us(beat: Instant, at: Instant) -> i32 {
    let us = |d: std::time::Duration| d.as_micros().min(i32::MAX as u128) as i32;
    if beat >= at { us(beat - at) } else { -us(at - beat).min(i32::MAX - 1) }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    const W: u8 = 1;

    #[test]
    fn one_input_per_tick_in_order_and_the_ack_names_it() {
        let t0 = Instant::now();
        let mut s = SeatInputs::new(HumanInput { keys: 0, yaw: 0.5 });
        assert_eq!(s.next_tick(t0).0, HumanInput { keys: 0, yaw: 0.5 });
        assert_eq!((s.ack(), s.starved), (0, 0), "no input yet is not a starvation");
        // A burst of three (a slow frame) is spread over three ticks.
        for seq in 1..=3 {
            assert!(s.push(seq, W, seq as f64, t0));
        }
        for seq in 1..=3 {
            let (i, skipped) = s.next_tick(t0);
            assert_eq!((i.yaw, s.ack(), skipped), (seq as f64, seq, 0));
        }
        // Empty: the last is repeated and the ack stays.
        let (i, _) = s.next_tick(t0);
        assert_eq!((i.keys, i.yaw, s.ack(), s.starved), (W, 3.0, 3, 1));
        assert!(s.was_starved());
        // Old and non-finite inputs are dropped; the sequence only grows.
        assert!(!s.push(3, W, 0.0, t0) && !s.push(2, W, 0.0, t0) && !s.push(9, W, f64::NAN, t0));
        assert!(s.push(4, 0xff, 1.0, t0));
        assert_eq!(s.next_tick(t0).0.keys, 0x0f);
        assert_eq!(s.next_seq(), 5);
    }

    #[test]
    fn held_keys_stay_held_and_a_deep_queue_skips_ahead() {
        let t0 = Instant::now();
        let mut s = SeatInputs::new(HumanInput::default());
        s.push(1, W, 0.0, t0);
        s.next_tick(t0);
        for _ in 0..100 {
            assert_eq!(s.next_tick(t0).0.keys, W);
        }
        for seq in 2..=(2 + INPUT_QUEUE_BOUND as u32 + 4) {
            s.push(seq, W, 0.0, t0);
        }
        let (_, skipped) = s.next_tick(t0);
        assert_eq!(skipped, 4);
        assert_eq!(s.depth(), INPUT_QUEUE_BOUND);
        assert_eq!(s.ack(), 6, "the oldest four were skipped, the fifth applied");
        assert_eq!(s.skipped, 4);
    }

    #[test]
    fn the_cap_holds_and_a_trial_reset_keeps_the_sequence() {
        let t0 = Instant::now();
        let mut s = SeatInputs::new(HumanInput::default());
        for seq in 1..=(INPUT_QUEUE_CAP as u32 + 10) {
            s.push(seq, W, 0.0, t0);
        }
        assert_eq!((s.depth(), s.skipped), (INPUT_QUEUE_CAP, 10));
        s.reset_trial(HumanInput { keys: 0, yaw: 2.0 });
        assert_eq!((s.depth(), s.ack(), s.next_seq()), (0, 0, INPUT_QUEUE_CAP as u32 + 11));
        assert_eq!(s.next_tick(t0).0.yaw, 2.0);
        s.push(80, W, 0.0, t0);
        s.release();
        assert_eq!(s.depth(), 0);
    }

    #[test]
    fn the_lead_is_the_beat_minus_the_arrival_of_the_input_applied() {
        let beat = Instant::now() + Duration::from_millis(100);
        let mut s = SeatInputs::new(HumanInput::default());
        assert_eq!(s.lead_us(), NO_LEAD);
        s.push(1, W, 0.0, beat - Duration::from_micros(4_250));
        s.push(2, W, 0.0, beat + Duration::from_micros(300));
        s.next_tick(beat);
        assert_eq!((s.ack(), s.lead_us()), (1, 4_250));
        // The second arrived 300 µs after the first beat: 19.7 ms before the next.
        s.next_tick(beat + Duration::from_millis(20));
        assert_eq!((s.ack(), s.lead_us()), (2, 19_700));
        // Read just after its beat: negative, still applied.
        s.push(3, W, 0.0, beat + Duration::from_micros(40_500));
        s.next_tick(beat + Duration::from_millis(40));
        assert_eq!((s.ack(), s.lead_us()), (3, -500));
        // An empty queue applies nothing new: no lead.
        s.next_tick(beat + Duration::from_millis(60));
        assert_eq!((s.ack(), s.lead_us(), s.starved), (3, NO_LEAD, 1));
        s.push(4, W, 0.0, beat);
        s.reset_trial(HumanInput::default());
        assert_eq!(s.lead_us(), NO_LEAD);
    }
}
