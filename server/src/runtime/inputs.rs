//! A seat's inputs: a small queue the room consumes exactly one input per tick from, so
//! that the ack of a snapshot names the input that tick applied and a client replaying
//! its inputs after the ack reproduces the room exactly (at any frame rate: a burst of
//! inputs is spread over as many ticks, not collapsed into the newest).
//!
//! - An empty queue at a tick (the next input is late) repeats the input applied last
//!   (held keys stay held until the next input, as they always have): a *starvation*,
//!   counted once an input of the trial has been applied. The repeat stands in for the
//!   input that is late: the ack moves on to its `seq` (a *presumed* input, up to
//!   [`PRESUMED_TICKS_MAX`] in a row, for a client that sent an input at each of the two
//!   ticks before: one that sends now and then is not late), and when it comes it is *late*: its tick was
//!   played, so it is not queued; the room amends that tick's step instead
//!   (`World::amend_human_step`, the difference between the input and the repeat), at the
//!   next tick that applies an input (so a client knows which snapshot holds the amends:
//!   the first with a lead after the repeats). A late input so costs the herder nothing —
//!   not a step the client never took, nor every later input a tick later. A client that
//!   goes silent is cut by the pong deadline (`ws.rs`), which releases its keys; one that
//!   goes quiet past the repeats' run has its newest (late) input held from there.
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

/// Ticks in a row a starvation may stand in for the late input (200 ms: a stall's worth);
/// past them a silent seat's repeats no longer move its ack, so a client that went quiet
/// loses at most this many inputs when it is heard again.
pub const PRESUMED_TICKS_MAX: u32 = 10;

/// One seat's queue, what it applied last, and its counters.
#[derive(Clone, Debug)]
pub struct SeatInputs {
    /// Inputs received and not yet applied, in `seq` order, with when they arrived.
    queue: VecDeque<(u32, HumanInput, Instant)>,
    /// Highest `seq` accepted, for the room's life (a reconnect continues from it).
    last_seq: u32,
    /// The input applied at the latest tick.
    current: HumanInput,
    /// Its `seq` (0: none yet this trial), or the `seq` a repeat stood in for.
    ack: u32,
    /// Whether a repeat may stand in for a late input (an input of this connection was
    /// applied this trial; false after [`Self::release`]).
    presume: bool,
    /// The `seq`s repeats stood in for whose input has not come, with the input repeated.
    presumed: VecDeque<(u32, HumanInput)>,
    /// Late inputs come since the last applied one: (input repeated, input late), amended
    /// at the next tick that applies an input.
    late_inputs: Vec<(HumanInput, HumanInput)>,
    /// The amends of the latest tick ([`Self::amends`]).
    amends: Vec<(HumanInput, HumanInput)>,
    /// Ticks in a row `current` has been repeated for.
    repeats: u32,
    /// Ticks in a row that applied a queued input (before the latest repeats).
    streak: u32,
    /// Whether the present run of repeats stands in for late inputs.
    run_presumes: bool,
    /// The lead of the input applied at the latest tick, µs ([`NO_LEAD`]: none applied).
    lead_us: i32,
    /// Ticks that found the queue empty after the seat's first input of the trial.
    pub starved: u64,
    /// Inputs dropped unapplied (queue over its bound or cap).
    pub skipped: u64,
    /// Inputs that came after their tick was played by a repeat (dropped).
    pub late: u64,
    /// `late` as [`Self::late_since`] last saw it.
    late_seen: u64,
}

impl SeatInputs {
    /// A seat that will start from `initial` (keys released, the condition's heading).
    pub fn new(initial: HumanInput) -> Self {
        Self {
            queue: VecDeque::new(),
            last_seq: 0,
            current: initial,
            ack: 0,
            presume: false,
            presumed: VecDeque::new(),
            late_inputs: Vec::new(),
            amends: Vec::new(),
            repeats: 0,
            streak: 0,
            run_presumes: false,
            lead_us: NO_LEAD,
            starved: 0,
            skipped: 0,
            late: 0,
            late_seen: 0,
        }
    }

    /// A client's input that reached the room `at`: queued if it is newer than every input
    /// before and its yaw is finite (only the four movement bits are kept), dropped as late
    /// if a repeat already stood in for it. Returns whether it was queued.
    pub fn push(&mut self, seq: u32, keys: u8, yaw: f64, at: Instant) -> bool {
        if seq <= self.last_seq || !yaw.is_finite() {
            return false;
        }
        self.last_seq = seq;
        if seq <= self.ack {
            // Its tick was played by a repeat: amended, not queued.
            if let Some(i) = self.presumed.iter().position(|&(s, _)| s == seq) {
                let (_, used) = self.presumed.remove(i).expect("found");
                self.late_inputs.push((used, HumanInput { keys: keys & 0x0f, yaw }));
            }
            self.late += 1;
            return false;
        }
        if self.queue.len() >= INPUT_QUEUE_CAP {
            self.queue.pop_front();
            self.skipped += 1;
        }
        self.queue.push_back((seq, HumanInput { keys: keys & 0x0f, yaw }, at));
        true
    }

    /// The input for the tick of the beat due at `beat`: the next queued one, or (queue
    /// empty) the last one again, standing in for the next `seq` while it may. Returns it
    /// with the number of inputs skipped at this tick.
    pub fn next_tick(&mut self, beat: Instant) -> (HumanInput, u64) {
        let mut skipped = 0;
        while self.queue.len() > INPUT_QUEUE_BOUND + 1 {
            self.queue.pop_front();
            skipped += 1;
        }
        self.skipped += skipped;
        self.amends.clear();
        match self.queue.pop_front() {
            Some((seq, input, at)) => {
                // The late inputs come so far are amended at this tick; a repeat whose
                // input never came (the client skipped it) stays as it was.
                self.amends.append(&mut self.late_inputs);
                self.presumed.clear();
                self.current = input;
                self.ack = seq;
                self.presume = true;
                self.streak = self.streak.saturating_add(1);
                self.repeats = 0;
                self.lead_us = lead_us(beat, at);
            }
            None => {
                self.lead_us = NO_LEAD;
                if self.ack > 0 {
                    self.starved += 1;
                    self.repeats += 1;
                    if self.repeats == 1 {
                        // A client that sends an input every tick (it just did, twice in a
                        // row) is late; one that sends now and then is not.
                        self.run_presumes = self.presume && self.streak >= 2;
                        self.streak = 0;
                    }
                    if self.run_presumes && self.repeats <= PRESUMED_TICKS_MAX {
                        self.ack = self.ack.saturating_add(1);
                        self.presumed.push_back((self.ack, self.current));
                    } else if let Some(&(_, newest)) = self.late_inputs.last() {
                        // The repeats outlasted what they may stand in for and no input
                        // after the late ones came: the client went quiet. Its newest
                        // input is held from here; the amends (for long-gone ticks) lapse.
                        self.current = newest;
                        self.late_inputs.clear();
                        self.presumed.clear();
                    }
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
        self.presume = false;
        self.forget_late();
        self.repeats = 0;
        self.streak = 0;
        self.lead_us = NO_LEAD;
    }

    /// The seat's client left: what it queued is dropped and its keys released.
    pub fn release(&mut self) {
        self.queue.clear();
        self.current.keys = 0;
        self.presume = false;
        self.forget_late();
        self.repeats = 0;
        self.streak = 0;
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

    fn forget_late(&mut self) {
        self.presumed.clear();
        self.late_inputs.clear();
        self.amends.clear();
    }

    /// The latest tick's amends, to apply before stepping it: (input a repeat stood in
    /// with, the late input it stood in for), oldest first.
    pub fn amends(&self) -> &[(HumanInput, HumanInput)] {
        &self.amends
    }

    /// Inputs dropped as late since the last call (for the metrics).
    pub fn late_since(&mut self) -> u64 {
        let n = self.late - self.late_seen;
        self.late_seen = self.late;
        n
    }

    /// Inputs waiting.
    pub fn depth(&self) -> usize {
        self.queue.len()
    }

    /// The `seq` a new connection of this seat starts at (past any a repeat stood in for).
    pub fn next_seq(&self) -> u32 {
        self.last_seq.max(self.ack).saturating_add(1)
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
        // Empty: the last is repeated, standing in for input 4.
        let (i, _) = s.next_tick(t0);
        assert_eq!((i.keys, i.yaw, s.ack(), s.starved), (W, 3.0, 4, 1));
        assert!(s.was_starved());
        // Old and non-finite inputs are dropped; the sequence only grows.
        assert!(!s.push(3, W, 0.0, t0) && !s.push(2, W, 0.0, t0) && !s.push(9, W, f64::NAN, t0));
        assert!(!s.push(4, W, 0.0, t0), "input 4's tick was played");
        assert!(s.push(5, 0xff, 1.0, t0));
        assert_eq!(s.next_tick(t0).0.keys, 0x0f);
        assert_eq!((s.ack(), s.next_seq(), s.late), (5, 6, 1));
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
        // One input, then none: a client that sends now and then, whose repeats stand in
        // for nothing.
        let first = s.next_seq();
        assert_eq!((first, s.ack()), (2, 1));
        for seq in first..=(first + INPUT_QUEUE_BOUND as u32 + 4) {
            s.push(seq, W, 0.0, t0);
        }
        let (_, skipped) = s.next_tick(t0);
        assert_eq!(skipped, 4);
        assert_eq!(s.depth(), INPUT_QUEUE_BOUND);
        assert_eq!(s.ack(), first + 4, "the oldest four were skipped, the fifth applied");
        assert_eq!((s.skipped, s.late), (4, 0));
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
        // An empty queue applies nothing new: no lead (the repeat stands in for input 4).
        s.next_tick(beat + Duration::from_millis(60));
        assert_eq!((s.ack(), s.lead_us(), s.starved), (4, NO_LEAD, 1));
        s.push(4, W, 0.0, beat);
        s.reset_trial(HumanInput::default());
        assert_eq!(s.lead_us(), NO_LEAD);
    }

    /// A client that replays its inputs after the ack (`Predictor`) against a room whose
    /// inputs come late now and then, one step of 0.1 m per input as in the room: with the
    /// repeat standing in for the late input, the replayed position is the room's exactly
    /// while keys are held; a tick's step the client never took (the old queue) is 0.1 m off.
    #[test]
    fn a_late_input_costs_no_step_while_keys_are_held() {
        let t0 = Instant::now();
        let mut s = SeatInputs::new(HumanInput::default());
        let (mut room_steps, mut sent) = (0u32, 0u32);
        // Every 7th tick's input arrives after its beat (with the next one).
        for tick in 1..=200u32 {
            if tick % 7 != 0 {
                while sent < tick {
                    sent += 1;
                    s.push(sent, W, 0.0, t0);
                }
            }
            let (input, _) = s.next_tick(t0);
            room_steps += u32::from(input.keys == W);
            // The client's replay: one step per input up to the ack, none pending.
            assert_eq!(room_steps, s.ack(), "tick {tick}: the room's position is the replay's");
        }
        assert_eq!((s.starved, s.late, s.skipped), (28, 28, 0));
        assert!(s.ack() >= 199 && s.depth() <= 1);
    }

    #[test]
    fn a_repeat_stands_in_for_a_bounded_run_and_never_after_the_client_left() {
        let t0 = Instant::now();
        let mut s = SeatInputs::new(HumanInput::default());
        s.push(1, W, 0.0, t0);
        s.next_tick(t0);
        s.push(2, W, 0.0, t0);
        s.next_tick(t0);
        for _ in 0..(PRESUMED_TICKS_MAX + 15) {
            s.next_tick(t0);
        }
        assert_eq!(s.ack(), 2 + PRESUMED_TICKS_MAX, "a long silence moves the ack a stall's worth");
        assert_eq!(s.next_seq(), 3 + PRESUMED_TICKS_MAX);
        // The stall's burst: what the repeats stood in for is late, the rest is applied.
        for seq in 3..=(2 + PRESUMED_TICKS_MAX + 3) {
            s.push(seq, W, 0.0, t0);
        }
        assert_eq!((s.late, s.depth()), (u64::from(PRESUMED_TICKS_MAX), 3));
        s.next_tick(t0);
        assert_eq!(s.ack(), 3 + PRESUMED_TICKS_MAX);
        assert_eq!(s.amends().len(), PRESUMED_TICKS_MAX as usize);
        // A seat whose client left: keys released, its repeats stand in for nothing.
        s.release();
        let ack = s.ack();
        for _ in 0..5 {
            assert_eq!(s.next_tick(t0).0.keys, 0);
        }
        assert_eq!(s.ack(), ack);
        // Nor before the trial's first input.
        s.reset_trial(HumanInput::default());
        s.next_tick(t0);
        assert_eq!((s.ack(), s.next_seq()), (0, 6 + PRESUMED_TICKS_MAX));
    }

    #[test]
    fn a_late_input_is_amended_at_the_next_tick_that_applies_one() {
        let t0 = Instant::now();
        let mut s = SeatInputs::new(HumanInput::default());
        let i = |keys: u8, yaw: f64| HumanInput { keys, yaw };
        for seq in 1..=2 {
            s.push(seq, W, 0.1, t0);
            s.next_tick(t0);
        }
        // Two ticks repeat input 2, standing in for 3 and 4; 3 comes late, 4 never (the
        // client skipped it); 5 is on time.
        s.next_tick(t0);
        s.next_tick(t0);
        assert_eq!(s.ack(), 4);
        assert!(!s.push(3, 0xf0 | 8, 0.2, t0));
        // Still repeating: nothing amended yet.
        s.next_tick(t0);
        assert_eq!((s.ack(), s.amends()), (5, &[][..]));
        assert!(s.push(6, W, 0.5, t0));
        s.next_tick(t0);
        assert_eq!(s.ack(), 6);
        assert_eq!(s.amends(), &[(i(W, 0.1), i(8, 0.2))], "3 amended, 4 and 5 stay as repeated");
        s.next_tick(t0);
        assert!(s.amends().is_empty(), "amends are for one tick");
        assert_eq!(s.late, 1);
    }

    #[test]
    fn a_client_that_sends_now_and_then_is_never_late_and_never_wedged() {
        let t0 = Instant::now();
        let mut s = SeatInputs::new(HumanInput::default());
        // One input, then quiet: the repeats stand in for nothing, the next input is applied.
        s.push(1, W, 0.0, t0);
        for _ in 0..30 {
            s.next_tick(t0);
        }
        assert_eq!(s.ack(), 1);
        assert!(s.push(2, 4, 0.0, t0));
        assert_eq!((s.next_tick(t0).0.keys, s.ack()), (4, 2));
        // Two in a row, then quiet: the repeats stand in for a stall's worth; an input sent
        // later is late, and once the run is past what it may stand in for it is held.
        s.push(3, W, 0.0, t0);
        s.next_tick(t0);
        for _ in 0..30 {
            s.next_tick(t0);
        }
        assert_eq!(s.ack(), 3 + PRESUMED_TICKS_MAX);
        assert!(!s.push(4, 8, 0.0, t0), "late");
        assert_eq!(s.next_tick(t0).0.keys, 8, "held from the next tick");
        assert!(s.amends().is_empty());
        assert!(s.push(s.next_seq(), 1, 0.0, t0));
        assert_eq!(s.next_tick(t0).0.keys, 1);
    }
}
