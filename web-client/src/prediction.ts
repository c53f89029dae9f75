// Client-side prediction of the participant's own herder, reconciled against the
// server's acknowledged input (Snapshot.acks). Pure: no DOM, no clock.

import type { FieldInfo } from "./protocol";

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

/** One tick of a human herder: move, then clamp inside the walls. */
export function stepHerder(p: Pose, keys: number, yaw: number, f: FieldInfo): Pose {
  const v = velocity(keys, yaw, f.human_speed);
  const hx = f.half_width - f.herder_radius, hy = f.half_depth - f.herder_radius;
  return {
    x: Math.min(hx, Math.max(-hx, p.x + v.x * f.dt)),
    y: Math.min(hy, Math.max(-hy, p.y + v.y * f.dt)),
  };
}

/** The client's input clock (one input per room tick of `FieldInfo.dt`), run from the frame loop: how many input ticks are due
 * at a frame (a slow frame sends a burst; the room queues them and applies one per tick).
 * It runs slightly ahead of the room so the room's queue for this seat stays shallow but
 * never empty: on the room's report of the queue depth (`Snapshot.queued`) it speeds up
 * by `adjust` while the recent minimum depth is 0, slows down while it is above `high`
 * (by `adjust` per input above it, at most five times that).
 * Pure: the caller passes the time. */
export class InputClock {
  private next: number | null = null;
  private window: { at: number; depth: number }[] = [];
  /** Input ticks per room tick (1 = the room's rate). */
  rate = 1;
  constructor(
    /** The room's tick, ms (`FieldInfo.dt` × 1000, from the welcome). */
    private dtMs: number,
    /** Most input ticks one frame may send (a longer hitch is not caught up). */
    private maxBurst = 10,
    /** The window the queue depth's minimum is taken over, ms. */
    private windowMs = 2000,
    /** Rate change while out of the band. */
    private adjust = 0.02,
    /** Slow down while the window's minimum depth is above this. */
    private high = 2,
  ) {}
  /** From a reset until the queue first holds an input after a tick: the first frame sends
   * one input ahead, and the rate follows a quarter of the window, five times as fast, so a
   * trial's first second is not a run of starved ticks. */
  warming = true;

  /** Start again (a new trial, a reconnect). */
  reset(): void {
    this.next = null;
    this.window = [];
    this.rate = 1;
    this.warming = true;
  }

  /** Input ticks due at local time `nowMs`. */
  due(nowMs: number): number {
    const step = this.dtMs / this.rate;
    // The first input ticks go one ahead: the room's queue starts with a cushion.
    if (this.next === null) this.next = nowMs - step;
    let n = 0;
    while (this.next <= nowMs && n < this.maxBurst) {
      this.next += step;
      n++;
    }
    if (this.next <= nowMs) this.next = nowMs + step; // a hitch: not caught up
    return n;
  }

  /** Fraction of the next input tick already elapsed at `nowMs` (for drawing). */
  fraction(nowMs: number): number {
    if (this.next === null) return 0;
    const step = this.dtMs / this.rate;
    return Math.min(1, Math.max(0, 1 - (this.next - nowMs) / step));
  }

  /** The room's queue depth for this seat after a tick, seen at local time `nowMs`. */
  observeQueue(depth: number, nowMs: number): void {
    this.window.push({ at: nowMs, depth });
    while (this.window.length && this.window[0].at < nowMs - this.windowMs) this.window.shift();
    const span = this.warming ? this.windowMs * 0.25 : this.windowMs;
    const adjust = this.warming ? this.adjust * 5 : this.adjust;
    if (this.window[0].at > nowMs - span * 0.9) return; // not a full window yet
    let min = Infinity;
    for (const w of this.window) if (w.at >= nowMs - span) min = Math.min(min, w.depth);
    if (this.warming && min >= 1) this.warming = false;
    // Slower the deeper the queue (a stall's burst drains in seconds, not tens of them).
    this.rate = min < 1 ? 1 + adjust : min > this.high ? 1 - Math.min(5, min - this.high) * adjust : 1;
  }

  /** The recent minimum queue depth the rate follows. */
  minQueue(): number | null {
    if (!this.window.length) return null;
    let min = Infinity;
    for (const w of this.window) min = Math.min(min, w.depth);
    return min;
  }
}

/** Keeps the inputs the server has not acknowledged and replays them on its state. */
export class Predictor {
  private pending: PendingInput[] = [];
  private server: Pose | null = null;
  private serverAck = 0;
  private predicted: Pose | null = null;
  /** Distance between the prediction before and after the last reconciliation, m. */
  lastError = 0;

  constructor(private field: FieldInfo) {}

  /** Forget everything (a new trial). */
  reset(): void {
    this.pending = [];
    this.server = null;
    this.serverAck = 0;
    this.predicted = null;
    this.lastError = 0;
  }

  /** A local tick with this input (also sent to the server with the same seq). */
  applyLocal(input: PendingInput): void {
    this.pending.push(input);
    if (this.predicted) this.predicted = stepHerder(this.predicted, input.keys, input.yaw, this.field);
  }

  /** The server's state of our herder after applying input `ack`. Older acks are ignored. */
  reconcile(pos: Pose, ack: number): void {
    if (this.server && ack < this.serverAck) return; // late or out-of-order snapshot
    this.server = pos;
    this.serverAck = ack;
    this.pending = this.pending.filter((i) => i.seq > ack);
    let p = pos;
    for (const i of this.pending) p = stepHerder(p, i.keys, i.yaw, this.field);
    if (this.predicted) this.lastError = Math.hypot(p.x - this.predicted.x, p.y - this.predicted.y);
    this.predicted = p;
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
