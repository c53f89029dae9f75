// Everything but the participant's own herder is drawn about two snapshots behind the
// newest, interpolated between the two snapshots around that moment. Pure.

export interface Sample { tick: number; values: number[] }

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

  /** Values at fractional `tick`: linear between the neighbours; clamped at the ends. */
  sampleAt(tick: number): number[] | null {
    const s = this.samples;
    if (!s.length) return null;
    if (tick <= s[0].tick) return s[0].values.slice();
    const last = s[s.length - 1];
    if (tick >= last.tick) {
      this.drawnTick = last.tick;
      return last.values.slice();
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
  constructor(private dtMs = 20) {}

  reset(): void {
    this.offset = null;
  }

  /** A snapshot of `tick` arrived at local time `nowMs`. */
  observe(tick: number, nowMs: number): void {
    const o = tick - nowMs / this.dtMs;
    // Follow the earliest-looking arrivals quickly, late (jittered) ones slowly.
    if (this.offset === null || o > this.offset) this.offset = o;
    else this.offset += (o - this.offset) * 0.02;
  }

  /** The server tick now, fractional. */
  now(nowMs: number): number | null {
    return this.offset === null ? null : nowMs / this.dtMs + this.offset;
  }
}

/** How far behind the newest snapshot others are drawn, ticks. */
export const INTERPOLATION_DELAY_TICKS = 2;
