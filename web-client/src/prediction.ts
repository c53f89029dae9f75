// Client-side prediction of the participant's own herder, reconciled against the
// server's acknowledged input (Snapshot.acks). Pure: no DOM, no clock.

import { NO_LEAD, type FieldInfo } from "./protocol";

export const KEY_W = 1, KEY_A = 2, KEY_S = 4, KEY_D = 8;

export interface Pose { x: number; y: number }

export interface PendingInput { seq: number; keys: number; yaw: number }

/** Velocity of held keys at `speed`, the server's rule (SPEC §3): 5 m/s in any direction. */
export function velocity(keys: number, yaw: number, speed: number): Pose {
  const fwd = (keys & KEY_W ? 1 : 0) - (keys & KEY_S ? 1 : 0);
  const right = (keys & KEY_D ? 1 : 0) - (keys & KEY_A ? 1 : 0);
  const s = Math.sin(yaw), c = Math.cos(yaw);
  const x = s * fwd + c * right, y = c * fwd - s * right;
  const n = Math.hypot(x, y);
  return n > 0 ? { x: (x / n) * speed, y: (y / n) * speed } : { x: 0, y: 0 };
}

/** A herder's position held inside the walls. */
function inField(x: number, y: number, f: FieldInfo): Pose {
  const hx = f.half_width - f.herder_radius, hy = f.half_depth - f.herder_radius;
  return { x: Math.min(hx, Math.max(-hx, x)), y: Math.min(hy, Math.max(-hy, y)) };
}

/** One tick of a human herder: move, then clamp inside the walls. */
export function stepHerder(p: Pose, keys: number, yaw: number, f: FieldInfo): Pose {
  const v = velocity(keys, yaw, f.human_speed);
  return inField(p.x + v.x * f.dt, p.y + v.y * f.dt, f);
}

/** The room's amend of a tick stepped with `used` that should have had `late` (the
 * simulator's `World::amend_human_step`): the difference of the two steps, held inside. */
export function amendStep(p: Pose, used: { keys: number; yaw: number }, late: { keys: number; yaw: number }, f: FieldInfo): Pose {
  const a = velocity(late.keys, late.yaw, f.human_speed), b = velocity(used.keys, used.yaw, f.human_speed);
  return inField(p.x + (a.x - b.x) * f.dt, p.y + (a.y - b.y) * f.dt, f);
}

/** The client's input clock (one input per room tick of `FieldInfo.dt`), run from the frame
 * loop: how many input ticks are due at a frame (a slow frame sends a burst; the room queues
 * them and applies one per tick). It is phase-locked to the room: each snapshot says how long
 * before its tick's beat the input it applied arrived (`Snapshot.leads_us`), and the clock
 * moves its phase so the smallest lead over the last `windowMs` stays near a margin
 * (`targetMs`): inputs arrive just before their tick, not a queue's depth of ticks early.
 * A shift of s ms moves every later input's lead by s, so the window's leads are moved with
 * it (and a lead reported for an input sent before a shift is moved by what came after):
 * the window always describes the present phase, and the clock does not overshoot.
 * A tick that applied no new input (a starvation) counts as a lead of −dt/4 (a run of them,
 * a stall, as one) and widens the margin by `marginStepMs` per starved tick, up to two ticks
 * (it narrows again by 1 ms per `marginDecayMs` without one), so the margin grows to what
 * the link's jitter needs and no further.
 * Pure: the caller passes the time. */
export class InputClock {
  private next: number | null = null;
  /** Recent leads, ms, as they would be at the present phase. */
  private window: { at: number; lead: number }[] = [];
  /** Phase shifts so far, ms (positive: inputs sent earlier). */
  private shifted = 0;
  /** Inputs sent and not yet acknowledged, with `shifted` when each was sent. */
  private sentAt: { seq: number; shifted: number }[] = [];
  private lastStarvedAt = -Infinity;
  private lastDecayAt = -Infinity;
  /** The margin aimed at now, ms (`targetMs` plus what starvations added). */
  margin: number;
  constructor(
    /** The room's tick, ms (`FieldInfo.dt` × 1000, from the welcome). */
    private dtMs: number,
    /** Most input ticks one frame may send (a longer hitch is not caught up). */
    private maxBurst = 10,
    /** The window the leads' minimum is taken over, ms. */
    private windowMs = 2000,
    /** The smallest lead aimed at, ms. */
    private targetMs = 4,
    /** No shift earlier while the window's minimum is at least this below the margin, ms. */
    private lowMs = 2,
    /** No shift later until the window's minimum is this far above the margin, ms. */
    private highMs = 8,
    /** Share of the error corrected per snapshot. */
    private gain = 0.25,
    /** Largest shift per snapshot, ms. */
    private maxShiftMs = 2,
    /** What each starvation adds to the margin, ms (up to three ticks). */
    private marginStepMs = 4,
    /** The margin narrows by 1 ms per this long without a starvation, ms. */
    private marginDecayMs = 10000,
  ) {
    this.margin = targetMs;
  }

  /** Start again (a new trial, a reconnect). The margin the link needed is kept. */
  reset(): void {
    this.next = null;
    this.window = [];
    this.sentAt = [];
    this.shifted = 0;
  }

  /** Input ticks due at local time `nowMs`. */
  due(nowMs: number): number {
    // The first input ticks go one ahead: the room's queue starts with a cushion, which
    // the leads then take back.
    if (this.next === null) this.next = nowMs - this.dtMs;
    let n = 0;
    while (this.next <= nowMs && n < this.maxBurst) {
      this.next += this.dtMs;
      n++;
    }
    if (this.next <= nowMs) this.next = nowMs + this.dtMs; // a hitch: not caught up
    return n;
  }

  /** Input `seq` was sent (call for each input of `due`). */
  sent(seq: number): void {
    this.sentAt.push({ seq, shifted: this.shifted });
    if (this.sentAt.length > 256) this.sentAt.shift();
  }

  /** The room played `n` input ticks before we sent their inputs (`Predictor.reconcile`):
   * they are not sent. The phase stays: each later input is for the tick it was for. */
  skip(n: number): void {
    if (this.next !== null && n > 0) this.next += n * this.dtMs;
  }

  /** Fraction of the next input tick already elapsed at `nowMs` (for drawing). */
  fraction(nowMs: number): number {
    if (this.next === null) return 0;
    return Math.min(1, Math.max(0, 1 - (this.next - nowMs) / this.dtMs));
  }

  /** A running snapshot's `acks[me]` and `leads_us[me]` (`NO_LEAD`: no new input applied),
   * seen at local time `nowMs`. */
  observeLead(ack: number, leadUs: number, nowMs: number): void {
    if (ack === 0) return; // nothing of this trial applied yet
    let lead: number;
    if (leadUs === NO_LEAD) {
      // A run of starved ticks (a stall) is one late input for the phase, and every tick
      // of it widens the margin.
      const inRun = nowMs - this.lastStarvedAt <= 1.5 * this.dtMs;
      this.margin = Math.min(this.margin + this.marginStepMs, 2 * this.dtMs);
      this.lastStarvedAt = nowMs;
      if (inRun) return;
      lead = -this.dtMs / 4;
    } else {
      let at = this.shifted;
      while (this.sentAt.length && this.sentAt[0].seq <= ack) {
        const s = this.sentAt.shift()!;
        if (s.seq === ack) at = s.shifted;
      }
      lead = leadUs / 1000 + (this.shifted - at);
    }
    // The margin narrows back while nothing starves.
    const quiet = nowMs - Math.max(this.lastStarvedAt, this.lastDecayAt);
    if (quiet >= this.marginDecayMs) {
      this.margin = Math.max(this.targetMs, this.margin - 1);
      this.lastDecayAt = nowMs;
    }
    this.window.push({ at: nowMs, lead });
    while (this.window.length && this.window[0].at < nowMs - this.windowMs) this.window.shift();
    // A few leads first (a frame rate's pattern repeats within 5 ticks), except after a starvation.
    if (this.window.length < 5 && leadUs !== NO_LEAD) return;
    const min = this.minLead()!;
    let error = 0;
    if (min < this.margin - this.lowMs) error = this.margin - min;
    else if (min > this.margin + this.highMs) error = this.margin - min;
    if (error === 0) return;
    const shift = Math.max(-this.maxShiftMs, Math.min(this.maxShiftMs, this.gain * error));
    if (this.next !== null) this.next -= shift;
    this.shifted += shift;
    for (const w of this.window) w.lead += shift;
  }

  /** The smallest lead over the window, ms, at the present phase (null: none yet). */
  minLead(): number | null {
    if (!this.window.length) return null;
    let min = Infinity;
    for (const w of this.window) min = Math.min(min, w.lead);
    return min;
  }
}

/** Keeps the inputs the server has not acknowledged and replays them on its state. */
export class Predictor {
  private pending: PendingInput[] = [];
  private server: Pose | null = null;
  private serverAck = 0;
  private predicted: Pose | null = null;
  /** The input applied locally last (null: none this trial). */
  private last: PendingInput | null = null;
  /** The input the room applied last (not a repeat): what its repeats stand in with. */
  private used: PendingInput | null = null;
  /** Our inputs whose ticks the room played with a repeat of `used`: it amends them when
   * it next applies an input (a snapshot with a lead), so until then we add the amends. */
  private presumed: PendingInput[] = [];
  /** Distance between the prediction before and after the last reconciliation, m. */
  lastError = 0;

  constructor(private field: FieldInfo) {}

  /** Forget everything (a new trial). */
  reset(): void {
    this.pending = [];
    this.server = null;
    this.serverAck = 0;
    this.predicted = null;
    this.last = null;
    this.used = null;
    this.presumed = [];
    this.lastError = 0;
  }

  /** A local tick with this input (also sent to the server with the same seq). */
  applyLocal(input: PendingInput): void {
    this.pending.push(input);
    this.last = input;
    if (this.predicted) this.predicted = stepHerder(this.predicted, input.keys, input.yaw, this.field);
  }

  /** The server's state of our herder after applying input `ack` (`leadUs`: the
   * snapshot's `leads_us` for us; `NO_LEAD`: the tick applied no new input). Older acks
   * are ignored. The room's late-input rule (server/src/runtime/inputs.rs): a tick whose
   * input had not come repeats the input applied last and the ack moves on; an input of
   * ours that comes late is amended into the position at the next tick that applies one,
   * so until that snapshot our prediction adds the amends itself. Returns how many inputs
   * the room played before we sent them (an ack past our last input): our prediction takes
   * those repeated steps too, and the caller skips those inputs (`InputClock.skip`, the
   * connection's seq), which the room would drop. */
  reconcile(pos: Pose, ack: number, leadUs = 0): number {
    if (this.server && ack < this.serverAck) return 0; // late or out-of-order snapshot
    const acked = this.pending.filter((i) => i.seq <= ack);
    this.pending = this.pending.filter((i) => i.seq > ack);
    if (leadUs !== NO_LEAD) {
      // The room applied `ack` itself, and amended every late input of ours before it.
      const applied = acked.find((i) => i.seq === ack);
      if (applied) this.used = applied;
      this.presumed = [];
    } else if (ack > this.serverAck) {
      this.presumed.push(...acked);
    }
    let ahead = 0;
    if (this.last && ack > this.last.seq) {
      ahead = ack - this.last.seq;
      const rep = this.used ?? this.last;
      for (let k = 0; k < ahead && this.predicted; k++) this.predicted = stepHerder(this.predicted, rep.keys, rep.yaw, this.field);
      this.last = { ...this.last, seq: ack };
    }
    this.server = pos;
    this.serverAck = ack;
    let p = pos;
    if (this.used) for (const i of this.presumed) p = amendStep(p, this.used, i, this.field);
    for (const i of this.pending) p = stepHerder(p, i.keys, i.yaw, this.field);
    if (this.predicted) this.lastError = Math.hypot(p.x - this.predicted.x, p.y - this.predicted.y);
    this.predicted = p;
    return ahead;
  }

  /** Where our herder is now, as far as we know. */
  position(): Pose | null {
    return this.predicted;
  }

  /** Inputs sent and not yet acknowledged. */
  unacknowledged(): number {
    return this.pending.length;
  }
}
