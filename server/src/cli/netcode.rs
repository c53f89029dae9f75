//! The browser's netcode, in Rust, so that `corral bot` sees what a participant sees:
//! the same client-side prediction (`web-client/src/prediction.ts`: `stepHerder`,
//! `Predictor`, `InputClock`) and interpolation (`web-client/src/interpolation.ts`:
//! `SnapshotBuffer`, `TickClock`, `AdaptiveDelay`). Keep the two in step: the same
//! names, the same numbers. Pure: callers pass the time.

use corral_protocol::{FieldInfo, NO_LEAD};
use corral_sim::TICK_MS;
use std::collections::VecDeque;

/// W, A, S, D bits.
const KEY_W: u8 = 1;
const KEY_A: u8 = 2;
const KEY_S: u8 = 4;
const KEY_D: u8 = 8;

/// Velocity of held keys at `speed` (the server's rule: 5 m/s in any direction).
pub fn velocity(keys: u8, yaw: f64, speed: f64) -> (f64, f64) {
    let fwd = (keys & KEY_W != 0) as i32 as f64 - (keys & KEY_S != 0) as i32 as f64;
    let right = (keys & KEY_D != 0) as i32 as f64 - (keys & KEY_A != 0) as i32 as f64;
    let (s, c) = yaw.sin_cos();
    let (x, y) = (s * fwd + c * right, c * fwd - s * right);
    let n = x.hypot(y);
    if n > 0.0 { (x / n * speed, y / n * speed) } else { (0.0, 0.0) }
}

/// One tick of a human herder: move, then clamp inside the walls.
pub fn step_herder(p: (f64, f64), keys: u8, yaw: f64, f: &FieldInfo) -> (f64, f64) {
    let v = velocity(keys, yaw, f.human_speed);
    in_field((p.0 + v.0 * f.dt, p.1 + v.1 * f.dt), f)
}

/// A herder's position held inside the walls.
fn in_field(p: (f64, f64), f: &FieldInfo) -> (f64, f64) {
    let (hx, hy) = (f.half_width - f.herder_radius, f.half_depth - f.herder_radius);
    (p.0.clamp(-hx, hx), p.1.clamp(-hy, hy))
}

/// The room's amend of a tick stepped with `used` that should have had `late`
/// (`World::amend_human_step`): the difference of the two steps, held inside.
pub fn amend_step(p: (f64, f64), used: &PendingInput, late: &PendingInput, f: &FieldInfo) -> (f64, f64) {
    let (a, b) = (velocity(late.keys, late.yaw, f.human_speed), velocity(used.keys, used.yaw, f.human_speed));
    in_field((p.0 + (a.0 - b.0) * f.dt, p.1 + (a.1 - b.1) * f.dt), f)
}

/// An input sent and not yet acknowledged.
#[derive(Clone, Copy, Debug)]
pub struct PendingInput {
    pub seq: u32,
    pub keys: u8,
    pub yaw: f64,
}

/// Keeps the inputs the server has not acknowledged and replays them on its state.
#[derive(Clone, Debug)]
pub struct Predictor {
    field: FieldInfo,
    pending: VecDeque<PendingInput>,
    server_ack: u32,
    has_server: bool,
    predicted: Option<(f64, f64)>,
    /// The input applied locally last (none this trial yet).
    last: Option<PendingInput>,
    /// The input the room applied last (not a repeat): what its repeats stand in with.
    used: Option<PendingInput>,
    /// Inputs whose ticks the room played with a repeat of `used`, amended by the room at
    /// its next tick that applies an input; until then the prediction adds the amends.
    presumed: Vec<PendingInput>,
    /// Distance between the prediction before and after the last reconciliation, m.
    pub last_error: f64,
}

impl Predictor {
    pub fn new(field: FieldInfo) -> Self {
        Self {
            field,
            pending: VecDeque::new(),
            server_ack: 0,
            has_server: false,
            predicted: None,
            last: None,
            used: None,
            presumed: Vec::new(),
            last_error: 0.0,
        }
    }

    /// Forget everything (a new trial).
    pub fn reset(&mut self) {
        *self = Self::new(self.field.clone());
    }

    /// A local tick with this input (also sent to the server with the same seq).
    pub fn apply_local(&mut self, input: PendingInput) {
        self.pending.push_back(input);
        self.last = Some(input);
        if let Some(p) = self.predicted {
            self.predicted = Some(step_herder(p, input.keys, input.yaw, &self.field));
        }
    }

    /// The server's state of our herder after applying input `ack` (`lead_us`: the
    /// snapshot's lead for us; [`NO_LEAD`]: the tick applied no new input); older acks are
    /// ignored. As `Predictor.reconcile` in prediction.ts: a late input of ours is amended
    /// by the room at its next tick that applies one, so until then the prediction adds
    /// the amends. Returns how many inputs the room played before they were sent (an ack
    /// past the last input): the prediction takes those repeated steps too, and the caller
    /// skips those inputs ([`InputClock::skip`] and its seq), which the room would drop.
    pub fn reconcile(&mut self, pos: (f64, f64), ack: u32, lead_us: i32) -> u32 {
        if self.has_server && ack < self.server_ack {
            return 0;
        }
        let mut acked = Vec::new();
        while self.pending.front().is_some_and(|i| i.seq <= ack) {
            acked.extend(self.pending.pop_front());
        }
        if lead_us != NO_LEAD {
            if let Some(applied) = acked.iter().find(|i| i.seq == ack) {
                self.used = Some(*applied);
            }
            self.presumed.clear();
        } else if ack > self.server_ack {
            self.presumed.extend(acked);
        }
        let mut ahead = 0;
        let rep = self.used.or(self.last);
        if let (Some(last), Some(rep)) = (self.last.as_mut().filter(|l| ack > l.seq), rep) {
            ahead = ack - last.seq;
            if let Some(mut q) = self.predicted {
                for _ in 0..ahead {
                    q = step_herder(q, rep.keys, rep.yaw, &self.field);
                }
                self.predicted = Some(q);
            }
            last.seq = ack;
        }
        self.has_server = true;
        self.server_ack = ack;
        let mut p = pos;
        if let Some(used) = self.used {
            for i in &self.presumed {
                p = amend_step(p, &used, i, &self.field);
            }
        }
        for i in &self.pending {
            p = step_herder(p, i.keys, i.yaw, &self.field);
        }
        if let Some(q) = self.predicted {
            self.last_error = (p.0 - q.0).hypot(p.1 - q.1);
        }
        self.predicted = Some(p);
        ahead
    }

    /// Where our herder is now, as far as we know.
    pub fn position(&self) -> Option<(f64, f64)> {
        self.predicted
    }
}

/// The 50 Hz input clock run from the frame loop, phase-locked to the room by the leads
/// its snapshots report (see `InputClock` in prediction.ts: the same rule, the same numbers).
#[derive(Clone, Debug)]
pub struct InputClock {
    next: Option<f64>,
    /// Recent leads (at, lead ms), as they would be at the present phase.
    window: VecDeque<(f64, f64)>,
    /// Phase shifts so far, ms (positive: inputs sent earlier).
    shifted: f64,
    /// Inputs sent and not yet acknowledged, with `shifted` when each was sent.
    sent_at: VecDeque<(u32, f64)>,
    last_starved_at: f64,
    last_decay_at: f64,
    /// The margin aimed at now, ms.
    pub margin: f64,
    dt_ms: f64,
    max_burst: u32,
    window_ms: f64,
    target_ms: f64,
    low_ms: f64,
    high_ms: f64,
    gain: f64,
    max_shift_ms: f64,
    margin_step_ms: f64,
    margin_decay_ms: f64,
}

impl Default for InputClock {
    fn default() -> Self {
        Self {
            next: None,
            window: VecDeque::new(),
            shifted: 0.0,
            sent_at: VecDeque::new(),
            last_starved_at: f64::NEG_INFINITY,
            last_decay_at: f64::NEG_INFINITY,
            margin: 4.0,
            dt_ms: TICK_MS,
            max_burst: 10,
            window_ms: 2000.0,
            target_ms: 4.0,
            low_ms: 2.0,
            high_ms: 8.0,
            gain: 0.25,
            max_shift_ms: 2.0,
            margin_step_ms: 4.0,
            margin_decay_ms: 10_000.0,
        }
    }
}

impl InputClock {
    /// Start again (a new trial, a reconnect). The margin the link needed is kept.
    pub fn reset(&mut self) {
        self.next = None;
        self.window.clear();
        self.sent_at.clear();
        self.shifted = 0.0;
    }

    /// Input ticks due at local time `now_ms`.
    pub fn due(&mut self, now_ms: f64) -> u32 {
        let step = self.dt_ms;
        // The first input ticks go one ahead: the room's queue starts with a cushion, which
        // the leads then take back.
        let next = self.next.get_or_insert(now_ms - step);
        let mut n = 0;
        while *next <= now_ms && n < self.max_burst {
            *next += step;
            n += 1;
        }
        if *next <= now_ms {
            *next = now_ms + step;
        }
        n
    }

    /// The room played `n` input ticks before their inputs were sent
    /// ([`Predictor::reconcile`]): they are not sent. The phase stays.
    pub fn skip(&mut self, n: u32) {
        if let Some(next) = self.next.as_mut() {
            *next += f64::from(n) * self.dt_ms;
        }
    }

    /// Input `seq` was sent (call for each input of `due`).
    pub fn sent(&mut self, seq: u32) {
        self.sent_at.push_back((seq, self.shifted));
        if self.sent_at.len() > 256 {
            self.sent_at.pop_front();
        }
    }

    /// A running snapshot's `acks[me]` and `leads_us[me]` ([`NO_LEAD`]: no new input
    /// applied), seen at `now_ms`.
    pub fn observe_lead(&mut self, ack: u32, lead_us: i32, now_ms: f64) {
        if ack == 0 {
            return;
        }
        let lead = if lead_us == NO_LEAD {
            // A run of starved ticks (a stall) is one late input for the phase, and every
            // tick of it widens the margin.
            let in_run = now_ms - self.last_starved_at <= 1.5 * self.dt_ms;
            self.margin = (self.margin + self.margin_step_ms).min(2.0 * self.dt_ms);
            self.last_starved_at = now_ms;
            if in_run {
                return;
            }
            -self.dt_ms / 4.0
        } else {
            let mut at = self.shifted;
            while let Some(&(seq, shifted)) = self.sent_at.front() {
                if seq > ack {
                    break;
                }
                self.sent_at.pop_front();
                if seq == ack {
                    at = shifted;
                }
            }
            lead_us as f64 / 1000.0 + (self.shifted - at)
        };
        if now_ms - self.last_starved_at.max(self.last_decay_at) >= self.margin_decay_ms {
            self.margin = (self.margin - 1.0).max(self.target_ms);
            self.last_decay_at = now_ms;
        }
        self.window.push_back((now_ms, lead));
        while self.window.front().is_some_and(|w| w.0 < now_ms - self.window_ms) {
            self.window.pop_front();
        }
        if self.window.len() < 5 && lead_us != NO_LEAD {
            return;
        }
        let min = self.min_lead().unwrap_or(lead);
        let error = if min < self.margin - self.low_ms || min > self.margin + self.high_ms { self.margin - min } else { 0.0 };
        if error == 0.0 {
            return;
        }
        let shift = (self.gain * error).clamp(-self.max_shift_ms, self.max_shift_ms);
        if let Some(next) = self.next.as_mut() {
            *next -= shift;
        }
        self.shifted += shift;
        for w in &mut self.window {
            w.1 += shift;
        }
    }

    /// The smallest lead over the window, ms, at the present phase.
    pub fn min_lead(&self) -> Option<f64> {
        self.window.iter().map(|w| w.1).reduce(f64::min)
    }
}

/// A short history of snapshots by tick (see `SnapshotBuffer` in interpolation.ts).
#[derive(Clone, Debug, Default)]
pub struct SnapshotBuffer {
    samples: VecDeque<(i64, Vec<f64>)>,
    drawn_tick: Option<i64>,
}

const BUFFER_CAPACITY: usize = 32;

impl SnapshotBuffer {
    pub fn clear(&mut self) {
        self.samples.clear();
        self.drawn_tick = None;
    }

    /// Adds a snapshot; false when it was dropped (duplicate or too late).
    pub fn push(&mut self, tick: i64, values: Vec<f64>) -> bool {
        if !self.samples.is_empty() && self.drawn_tick.is_some_and(|d| tick <= d) {
            return false;
        }
        let mut i = self.samples.len();
        while i > 0 && self.samples[i - 1].0 > tick {
            i -= 1;
        }
        if i > 0 && self.samples[i - 1].0 == tick {
            return false;
        }
        self.samples.insert(i, (tick, values));
        if self.samples.len() > BUFFER_CAPACITY {
            self.samples.pop_front();
        }
        true
    }

    pub fn newest_tick(&self) -> Option<i64> {
        self.samples.back().map(|s| s.0)
    }

    /// Values at fractional `tick`; past the newest, entities `[x, y, vx, vy]` move on
    /// along their velocity for at most `extrapolate` ticks of `dt`.
    pub fn sample_at(&mut self, tick: f64, extrapolate: f64, dt: f64) -> Option<Vec<f64>> {
        let s = &self.samples;
        let first = s.front()?;
        if tick <= first.0 as f64 {
            return Some(first.1.clone());
        }
        let last = s.back()?;
        if tick >= last.0 as f64 {
            self.drawn_tick = Some(last.0);
            let ahead = (tick - last.0 as f64).min(extrapolate) * dt;
            let v = &last.1;
            return Some(
                v.iter().enumerate().map(|(k, x)| if k % 4 < 2 && ahead > 0.0 { x + v[k + 2] * ahead } else { *x }).collect(),
            );
        }
        let mut i = 1;
        while (s[i].0 as f64) < tick {
            i += 1;
        }
        let (a, b) = (&s[i - 1], &s[i]);
        let t = (tick - a.0 as f64) / (b.0 - a.0) as f64;
        self.drawn_tick = Some(a.0);
        Some(a.1.iter().zip(&b.1).map(|(x, y)| x + (y - x) * t).collect())
    }
}

/// Where a snapshot sits on its trial's timeline (see `timelineTick` in interpolation.ts):
/// the world's tick while running, minus the ticks still to count in the countdown, None
/// in the phases where the world's tick stands still.
pub fn timeline_tick(phase: corral_protocol::Phase, tick: u64, phase_left_s: Option<f64>) -> Option<i64> {
    match (phase, phase_left_s) {
        (corral_protocol::Phase::Running, _) => Some(tick as i64),
        (corral_protocol::Phase::Countdown, Some(left)) => Some(-(left / (TICK_MS / 1e3)).round() as i64),
        _ => None,
    }
}

/// Estimates the server's current tick from arrivals (see `TickClock`).
#[derive(Clone, Debug, Default)]
pub struct TickClock {
    offset: Option<f64>,
}

impl TickClock {
    pub fn reset(&mut self) {
        self.offset = None;
    }

    /// A snapshot of `tick` arrived at `now_ms`; returns how late it was, ticks.
    pub fn observe(&mut self, tick: i64, now_ms: f64) -> f64 {
        let o = tick as f64 - now_ms / TICK_MS;
        match self.offset {
            Some(off) if o <= off => {
                self.offset = Some(off + (o - off) * 0.02);
                off - o
            }
            _ => {
                self.offset = Some(o);
                0.0
            }
        }
    }

    /// The server tick now, fractional.
    pub fn now(&self, now_ms: f64) -> Option<f64> {
        self.offset.map(|o| now_ms / TICK_MS + o)
    }
}

/// Fewest and most ticks others are drawn behind the newest snapshot.
pub const MIN_DELAY_TICKS: f64 = 2.0;
pub const MAX_DELAY_TICKS: f64 = 10.0;
/// Ticks of extrapolation across a gap.
pub const EXTRAPOLATION_TICKS: f64 = 4.0;

/// The interpolation delay following the arrivals' jitter (see `AdaptiveDelay`).
#[derive(Clone, Debug)]
pub struct AdaptiveDelay {
    late: VecDeque<(f64, f64)>,
    /// The delay now, ticks.
    pub delay: f64,
    window_ms: f64,
}

impl Default for AdaptiveDelay {
    fn default() -> Self {
        Self { late: VecDeque::new(), delay: MIN_DELAY_TICKS, window_ms: 3000.0 }
    }
}

impl AdaptiveDelay {
    pub fn reset(&mut self) {
        *self = Self::default();
    }

    pub fn observe(&mut self, late_ticks: f64, now_ms: f64) {
        self.late.push_back((now_ms, late_ticks));
        while self.late.front().is_some_and(|l| l.0 < now_ms - self.window_ms) {
            self.late.pop_front();
        }
    }

    pub fn target(&self) -> f64 {
        if self.late.is_empty() {
            return MIN_DELAY_TICKS;
        }
        let mut v: Vec<f64> = self.late.iter().map(|l| l.1).collect();
        v.sort_by(f64::total_cmp);
        let p95 = v[((0.95 * v.len() as f64).floor() as usize).min(v.len() - 1)];
        (p95 + 1.0).clamp(MIN_DELAY_TICKS, MAX_DELAY_TICKS)
    }

    pub fn advance(&mut self, elapsed_ticks: f64) -> f64 {
        let want = self.target();
        let step = elapsed_ticks.max(0.0) * if want > self.delay { 0.25 } else { 0.05 };
        self.delay += (want - self.delay).clamp(-step, step);
        self.delay
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use corral_sim::TICK_S;

    fn field() -> FieldInfo {
        FieldInfo { half_width: 60.0, half_depth: 45.0, cz_radius: 4.0, dt: TICK_S, human_speed: 5.0, herder_radius: 0.5 }
    }

    /// As prediction.test.ts: the steps the room played before the inputs were sent.
    #[test]
    fn takes_the_steps_the_room_played_ahead_and_skips_their_inputs() {
        let mut p = Predictor::new(field());
        p.reconcile((0.0, 0.0), 0, 0);
        for seq in 1..=3 {
            p.apply_local(PendingInput { seq, keys: KEY_W, yaw: 0.0 });
        }
        assert_eq!(p.reconcile((0.0, 0.5), 5, NO_LEAD), 2);
        assert!(p.last_error < 1e-9 && (p.position().unwrap().1 - 0.5).abs() < 1e-9);
        p.apply_local(PendingInput { seq: 6, keys: KEY_W, yaw: 0.0 });
        p.apply_local(PendingInput { seq: 7, keys: KEY_W, yaw: 0.0 });
        assert_eq!(p.reconcile((0.0, 0.6), 6, 0), 0, "an ack within the inputs in flight");
        assert!(p.last_error < 1e-9);
        let mut c = InputClock::default();
        assert_eq!(c.due(0.0), 2);
        c.skip(2);
        assert_eq!((c.due(50.0), c.due(60.0)), (0, 1));
    }

    /// As prediction.test.ts: a late input the room repeated for and amends later.
    #[test]
    fn adds_the_amend_the_room_will_make_for_a_late_input() {
        let f = field();
        let mut p = Predictor::new(f.clone());
        p.reconcile((0.0, 0.0), 0, 0);
        let (w, d) = (PendingInput { seq: 1, keys: KEY_W, yaw: 0.0 }, PendingInput { seq: 2, keys: KEY_D, yaw: 0.0 });
        p.apply_local(w);
        p.reconcile((0.0, 0.1), 1, 3_000);
        p.apply_local(d);
        p.apply_local(PendingInput { seq: 3, keys: KEY_D, yaw: 0.0 });
        // Input 2 was late: the room repeated 1 (forward) for its tick.
        p.reconcile((0.0, 0.2), 2, NO_LEAD);
        assert!(p.last_error < 1e-9, "the amend to come is in the prediction: {}", p.last_error);
        // 2 came, was amended, and 3 applied: (0.2, 0.1).
        let amended = amend_step((0.0, 0.2), &w, &d, &f);
        let now = step_herder(amended, KEY_D, 0.0, &f);
        assert!((now.0 - 0.2).abs() < 1e-9 && (now.1 - 0.1).abs() < 1e-9);
        p.reconcile(now, 3, 5_000);
        assert!(p.last_error < 1e-9 && p.position() == Some(now));
    }

    /// The same cases as prediction.test.ts.
    #[test]
    fn replays_unacknowledged_inputs_like_the_browser() {
        let mut p = Predictor::new(field());
        p.reconcile((0.0, 0.0), 0, 0);
        for seq in 1..=10 {
            p.apply_local(PendingInput { seq, keys: KEY_W, yaw: 0.0 });
        }
        assert!((p.position().unwrap().1 - 1.0).abs() < 1e-9);
        p.reconcile((0.0, 0.4), 4, 0);
        assert!((p.position().unwrap().1 - 1.0).abs() < 1e-9 && p.last_error < 1e-9);
        p.reconcile((0.0, 0.2), 2, 0);
        assert!((p.position().unwrap().1 - 1.0).abs() < 1e-9, "a late ack is ignored");
        let v = velocity(KEY_W | KEY_D, 0.0, 5.0);
        assert!((v.0.hypot(v.1) - 5.0).abs() < 1e-12 && v.0 > 0.0 && v.1 > 0.0);
        let mut q = (59.0, 0.0);
        for _ in 0..100 {
            q = step_herder(q, KEY_W, std::f64::consts::FRAC_PI_2, &field());
        }
        assert_eq!(q.0, 59.5);
    }

    #[test]
    fn interpolates_extrapolates_and_adapts() {
        let mut b = SnapshotBuffer::default();
        b.push(10, vec![0.0, 10.0, 50.0, 0.0]);
        b.push(12, vec![2.0, 14.0, 50.0, 0.0]);
        assert_eq!(b.sample_at(11.0, 0.0, TICK_S).unwrap()[..2], [1.0, 12.0]);
        assert_eq!(b.sample_at(14.0, 0.0, TICK_S).unwrap()[0], 2.0, "held without extrapolation");
        let e = b.sample_at(20.0, 4.0, TICK_S).unwrap();
        assert!((e[0] - (2.0 + 50.0 * 0.08)).abs() < 1e-9, "4 ticks along vx at most: {e:?}");
        let mut c = TickClock::default();
        assert_eq!(c.observe(100, 1000.0), 0.0);
        assert!((c.observe(101, 1030.0) - 0.5).abs() < 1e-9, "10 ms late = half a tick");
        let mut d = AdaptiveDelay::default();
        for i in 0..150 {
            d.observe(if i % 10 == 0 { 6.0 } else { 0.5 }, i as f64 * TICK_MS);
        }
        assert!((d.target() - 7.0).abs() < 1e-9);
        for _ in 0..100 {
            d.advance(1.0);
        }
        assert!((d.delay - 7.0).abs() < 1e-9);
        // 50 input ticks a second at the room's rate, and one more at the start: the queue's
        // cushion.
        let mut k = InputClock::default();
        assert_eq!(k.due(0.0), 2);
        assert_eq!((1..=20).map(|i| k.due(i as f64 * 50.0)).sum::<u32>(), 50);
        // Leads of 30–46 ms (a queue's depth): shifted later until the least is in the band,
        // the window's leads moving with each shift.
        let mut seq = 0;
        for i in 0..20 {
            seq += 1;
            k.sent(seq);
            k.observe_lead(seq, 30_000 + (i % 5) * 4_000, 1000.0 + i as f64 * 20.0);
        }
        let min = k.min_lead().unwrap();
        assert!((2.0..=12.0).contains(&min), "{min}");
        // A stall: three starved ticks widen the margin by 4 ms each and shift earlier once.
        for i in 20..23 {
            k.observe_lead(seq, NO_LEAD, 1000.0 + i as f64 * 20.0);
        }
        assert_eq!(k.margin, 16.0);
        assert!(k.min_lead().unwrap() < 0.0);
        k.reset();
        assert_eq!((k.margin, k.min_lead()), (16.0, None));
    }
}
