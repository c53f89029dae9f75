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

use corral_sim::HumanInput;
use std::collections::VecDeque;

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
    /// Inputs received and not yet applied, in `seq` order.
    queue: VecDeque<(u32, HumanInput)>,
    /// Highest `seq` accepted, for the room's life (a reconnect continues from it).
    last_seq: u32,
    /// The input applied at the latest tick.
    current: HumanInput,
    /// Its `seq` (0: none yet this trial).
    ack: u32,
    /// Ticks in a row `current` has been repeated for.
    repeats: u32,
    /// Ticks that found the queue empty after the seat's first input of the trial.
    pub starved: u64,
    /// Inputs dropped unapplied (queue over its bound or cap).
    pub skipped: u64,
}

impl SeatInputs {
    /// A seat that will start from `initial` (keys released, the condition's heading).
    pub fn new(initial: HumanInput) -> Self {
        Self { queue: VecDeque::new(), last_seq: 0, current: initial, ack: 0, repeats: 0, starved: 0, skipped: 0 }
    }

    /// A client's input: queued if it is newer than every input before and its yaw is
    /// finite (only the four movement bits are kept). Returns whether it was queued.
    pub fn push(&mut self, seq: u32, keys: u8, yaw: f64) -> bool {
        if seq <= self.last_seq || !yaw.is_finite() {
            return false;
        }
        self.last_seq = seq;
        if self.queue.len() >= INPUT_QUEUE_CAP {
            self.queue.pop_front();
            self.skipped += 1;
        }
        self.queue.push_back((seq, HumanInput { keys: keys & 0x0f, yaw }));
        true
    }

    /// The input for this tick: the next queued one, or (queue empty) the last one again.
    /// Returns it with the number of inputs skipped at this tick.
    pub fn next_tick(&mut self) -> (HumanInput, u64) {
        let mut skipped = 0;
        while self.queue.len() > INPUT_QUEUE_BOUND + 1 {
            self.queue.pop_front();
            skipped += 1;
        }
        self.skipped += skipped;
        match self.queue.pop_front() {
            Some((seq, input)) => {
                self.current = input;
                self.ack = seq;
                self.repeats = 0;
            }
            None => {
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
    }

    /// The seat's client left: what it queued is dropped and its keys released.
    pub fn release(&mut self) {
        self.queue.clear();
        self.current.keys = 0;
        self.repeats = 0;
    }

    /// `seq` of the input applied at the latest tick (0: none yet this trial).
    pub fn ack(&self) -> u32 {
        self.ack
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

#[cfg(test)]
mod tests {
    use super::*;

    const W: u8 = 1;

    #[test]
    fn one_input_per_tick_in_order_and_the_ack_names_it() {
        let mut s = SeatInputs::new(HumanInput { keys: 0, yaw: 0.5 });
        assert_eq!(s.next_tick().0, HumanInput { keys: 0, yaw: 0.5 });
        assert_eq!((s.ack(), s.starved), (0, 0), "no input yet is not a starvation");
        // A burst of three (a slow frame) is spread over three ticks.
        for seq in 1..=3 {
            assert!(s.push(seq, W, seq as f64));
        }
        for seq in 1..=3 {
            let (i, skipped) = s.next_tick();
            assert_eq!((i.yaw, s.ack(), skipped), (seq as f64, seq, 0));
        }
        // Empty: the last is repeated and the ack stays.
        let (i, _) = s.next_tick();
        assert_eq!((i.keys, i.yaw, s.ack(), s.starved), (W, 3.0, 3, 1));
        assert!(s.was_starved());
        // Old and non-finite inputs are dropped; the sequence only grows.
        assert!(!s.push(3, W, 0.0) && !s.push(2, W, 0.0) && !s.push(9, W, f64::NAN));
        assert!(s.push(4, 0xff, 1.0));
        assert_eq!(s.next_tick().0.keys, 0x0f);
        assert_eq!(s.next_seq(), 5);
    }

    #[test]
    fn held_keys_stay_held_and_a_deep_queue_skips_ahead() {
        let mut s = SeatInputs::new(HumanInput::default());
        s.push(1, W, 0.0);
        s.next_tick();
        for _ in 0..100 {
            assert_eq!(s.next_tick().0.keys, W);
        }
        for seq in 2..=(2 + INPUT_QUEUE_BOUND as u32 + 4) {
            s.push(seq, W, 0.0);
        }
        let (_, skipped) = s.next_tick();
        assert_eq!(skipped, 4);
        assert_eq!(s.depth(), INPUT_QUEUE_BOUND);
        assert_eq!(s.ack(), 6, "the oldest four were skipped, the fifth applied");
        assert_eq!(s.skipped, 4);
    }

    #[test]
    fn the_cap_holds_and_a_trial_reset_keeps_the_sequence() {
        let mut s = SeatInputs::new(HumanInput::default());
        for seq in 1..=(INPUT_QUEUE_CAP as u32 + 10) {
            s.push(seq, W, 0.0);
        }
        assert_eq!((s.depth(), s.skipped), (INPUT_QUEUE_CAP, 10));
        s.reset_trial(HumanInput { keys: 0, yaw: 2.0 });
        assert_eq!((s.depth(), s.ack(), s.next_seq()), (0, 0, INPUT_QUEUE_CAP as u32 + 11));
        assert_eq!(s.next_tick().0.yaw, 2.0);
        s.push(80, W, 0.0);
        s.release();
        assert_eq!(s.depth(), 0);
    }
}
