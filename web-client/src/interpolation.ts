// Everything but the participant's own herder is drawn a little behind the newest
// snapshot, interpolated between the two snapshots around that moment. How far behind
// follows the measured jitter of snapshot arrivals (`AdaptiveDelay`: 2–10 ticks); across
// a gap (a stall) positions are extrapolated along their velocities for a few ticks
// only, then held. Pure.

import type { Phase } from "./protocol";

export interface Sample { tick: number; values: number[] }

/** Where a snapshot sits on its trial's timeline, ticks: the world's tick while the trial
 * runs, and during its countdown minus the ticks still to count (… -2, -1, then tick 0 at
 * the start), so the tick clock and the interpolation delay have learnt the link — and
 * the buffer holds the start positions — by the first running frame: no start-up freeze.
 * Null in the other phases, where the world's tick stands still (nothing to learn). */
export function timelineTick(phase: Phase, tick: number, phaseLeftS: number | null, dt: number): number | null {
  if (phase === "running") return tick;
  if (phase === "countdown" && phaseLeftS !== null && dt > 0) return -Math.round(phaseLeftS / dt);
  return null;
}

/** A short history of snapshots by tick: out-of-order ones are slotted in, duplicates
 * and ones older than what has already been drawn are dropped. */
export class SnapshotBuffer {
  private samples: Sample[] = [];
  private drawnTick = -Infinity;
  constructor(private capacity = 32) {}

  clear(): void {
    this.samples = [];
    this.drawnTick = -Infinity;
  }

  /** Adds a snapshot; returns false when it was dropped (duplicate or too late). */
  push(s: Sample): boolean {
    if (s.tick <= this.drawnTick && this.samples.length > 0) return false;
    let i = this.samples.length;
    while (i > 0 && this.samples[i - 1].tick > s.tick) i--;
    if (i > 0 && this.samples[i - 1].tick === s.tick) return false;
    this.samples.splice(i, 0, s);
    if (this.samples.length > this.capacity) this.samples.shift();
    return true;
  }

  newestTick(): number | null {
    return this.samples.length ? this.samples[this.samples.length - 1].tick : null;
  }

  size(): number {
    return this.samples.length;
  }

  /** Values at fractional `tick`: linear between the neighbours; clamped at the ends.
   * Past the newest, with `extrapolate` > 0 and `velocityOf(k)` naming the index of
   * value k's rate (per second, -1: none), values move on along it for at most that
   * many ticks of `dt` s (the room's tick, `FieldInfo.dt`; needed only to extrapolate). */
  sampleAt(tick: number, extrapolate = 0, dt = 0, velocityOf: (k: number) => number = () => -1): number[] | null {
    const s = this.samples;
    if (!s.length) return null;
    if (tick <= s[0].tick) return s[0].values.slice();
    const last = s[s.length - 1];
    if (tick >= last.tick) {
      this.drawnTick = last.tick;
      const ahead = Math.min(tick - last.tick, extrapolate) * dt;
      if (ahead <= 0) return last.values.slice();
      return last.values.map((v, k) => {
        const r = velocityOf(k);
        return r >= 0 ? v + last.values[r] * ahead : v;
      });
    }
    let i = 1;
    while (s[i].tick < tick) i++;
    const a = s[i - 1], b = s[i];
    const t = (tick - a.tick) / (b.tick - a.tick);
    this.drawnTick = a.tick;
    return a.values.map((v, k) => v + (b.values[k] - v) * t);
  }
}

/** Estimates the server's current tick from arrivals (ms on the local clock), so the
 * render tick advances smoothly between snapshots. */
export class TickClock {
  private offset: number | null = null; // tick - now / dt
  /** `dtMs`: the room's tick, ms (`FieldInfo.dt` × 1000, from the welcome). */
  constructor(private dtMs: number) {}

  reset(): void {
    this.offset = null;
  }

  /** A snapshot of `tick` arrived at local time `nowMs`; returns how late it was against
   * the clock's estimate, ticks (0 for the earliest-looking arrivals). */
  observe(tick: number, nowMs: number): number {
    const o = tick - nowMs / this.dtMs;
    // Follow the earliest-looking arrivals quickly, late (jittered) ones slowly.
    if (this.offset === null || o > this.offset) {
      this.offset = o;
      return 0;
    }
    const late = this.offset - o;
    this.offset += (o - this.offset) * 0.02;
    return late;
  }

  /** The server tick now, fractional. */
  now(nowMs: number): number | null {
    return this.offset === null ? null : nowMs / this.dtMs + this.offset;
  }
}

/** How far behind the newest snapshot others are drawn at least, ticks. */
export const INTERPOLATION_DELAY_TICKS = 2;
/** ... and at most. */
export const MAX_INTERPOLATION_DELAY_TICKS = 10;
/** How far past the newest snapshot positions are extrapolated across a gap, ticks. */
export const EXTRAPOLATION_TICKS = 4;

/** The interpolation delay, following the jitter of snapshot arrivals: the 95th
 * percentile of their lateness over the last `windowMs`, plus a tick, bounded to 2–10
 * ticks. It grows quickly (the render slows by up to 25 %) and shrinks slowly (5 %), so
 * drawn motion never jumps. */
export class AdaptiveDelay {
  private late: { at: number; ticks: number }[] = [];
  /** The delay now, ticks. */
  delay = INTERPOLATION_DELAY_TICKS;
  constructor(private windowMs = 3000, private min = INTERPOLATION_DELAY_TICKS, private max = MAX_INTERPOLATION_DELAY_TICKS) {}

  reset(): void {
    this.late = [];
    this.delay = this.min;
  }

  /** A snapshot arrived `lateTicks` late (`TickClock.observe`) at `nowMs`. */
  observe(lateTicks: number, nowMs: number): void {
    this.late.push({ at: nowMs, ticks: lateTicks });
    while (this.late.length && this.late[0].at < nowMs - this.windowMs) this.late.shift();
  }

  /** The delay this frame wants, ticks. */
  target(): number {
    if (!this.late.length) return this.min;
    const v = this.late.map((l) => l.ticks).sort((a, b) => a - b);
    const p95 = v[Math.min(v.length - 1, Math.floor(0.95 * v.length))];
    return Math.min(this.max, Math.max(this.min, p95 + 1));
  }

  /** Moves the delay towards the target over `elapsedTicks` of render time; returns it. */
  advance(elapsedTicks: number): number {
    const want = this.target();
    const step = Math.max(0, elapsedTicks) * (want > this.delay ? 0.25 : 0.05);
    this.delay += Math.max(-step, Math.min(step, want - this.delay));
    return this.delay;
  }
}
