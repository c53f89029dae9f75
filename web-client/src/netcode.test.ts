// The client's prediction and input clock against a simulated room that does what the
// server does (server/src/inputs.rs): one queued input per tick, the last repeated when
// the queue is empty, skipping past a bound; acks name the input applied. Through a
// simulated network with one-way delay and in-order jitter (as TCP delivers), at 60 and
// 20 frames per second. In the steady state the own herder is never corrected.

import { describe, expect, it } from "vitest";
import { InputClock, KEY_D, KEY_W, Predictor, amendStep, stepHerder, type Pose } from "./prediction";
import { NO_LEAD, type FieldInfo } from "./protocol";

const field: FieldInfo = { half_width: 60, half_depth: 45, cz_radius: 4, dt: 0.02, human_speed: 5, herder_radius: 0.5 };
const QUEUE_BOUND = 12;
/** server/src/runtime/inputs.rs: ticks in a row a repeat may stand in for a late input. */
const PRESUMED_TICKS_MAX = 10;

function rng(seed: number): () => number {
  let a = seed >>> 0;
  return () => {
    a = (a + 0x6d2b79f5) >>> 0;
    let t = a;
    t = Math.imul(t ^ (t >>> 15), t | 1);
    t ^= t + Math.imul(t ^ (t >>> 7), t | 61);
    return ((t ^ (t >>> 14)) >>> 0) / 4294967296;
  };
}

/** One direction of a TCP-like link: delay + gaussian jitter, never reordered; a stall
 * holds one message (and so everything behind it) `stallMs` more. */
class Link<T> {
  private q: { at: number; m: T }[] = [];
  private last = 0;
  constructor(private delayMs: number, private jitterMs: number, private r: () => number, private stallProb = 0, private stallMs = 0) {}
  send(now: number, m: T): void {
    const g = Math.sqrt(-2 * Math.log(1 - this.r())) * Math.cos(2 * Math.PI * this.r());
    let at = now + Math.max(0, this.delayMs + g * this.jitterMs);
    if (this.r() < this.stallProb) at += this.stallMs;
    at = Math.max(at, this.last);
    this.last = at;
    this.q.push({ at, m });
  }
  receive(now: number): T[] {
    const out: T[] = [];
    while (this.q.length && this.q[0].at <= now) out.push(this.q.shift()!.m);
    return out;
  }
}

interface Input { seq: number; keys: number; yaw: number; at?: number }
interface Snap { pos: Pose; ack: number; queued: number; leadUs: number }

/** The room's side of one seat, as server/src/inputs.rs and room.rs do it. */
class Room {
  pos: Pose = { x: 0, y: 0 };
  private queue: Input[] = [];
  private current: Input = { seq: 0, keys: 0, yaw: 0 };
  private lastSeq = 0;
  /** The seq applied, or that a repeat stood in for. */
  private ack = 0;
  private repeats = 0;
  private streak = 0;
  private runPresumes = false;
  /** Seqs a repeat stood in for, with the input repeated; late inputs to amend. */
  private presumed: { seq: number; used: Input }[] = [];
  private lateInputs: { used: Input; late: Input }[] = [];
  starved = 0;
  skipped = 0;
  late = 0;
  push(i: Input, at: number): void {
    if (i.seq <= this.lastSeq) return;
    this.lastSeq = i.seq;
    if (i.seq <= this.ack) {
      // Its tick was played by a repeat: amended at the next tick that applies an input.
      const k = this.presumed.findIndex((p) => p.seq === i.seq);
      if (k >= 0) this.lateInputs.push({ used: this.presumed.splice(k, 1)[0].used, late: i });
      this.late++;
      return;
    }
    this.queue.push({ ...i, at });
  }
  tick(beat: number): Snap {
    while (this.queue.length > QUEUE_BOUND + 1) {
      this.queue.shift();
      this.skipped++;
    }
    const next = this.queue.shift();
    let leadUs = NO_LEAD;
    if (next) {
      for (const a of this.lateInputs) this.pos = amendStep(this.pos, a.used, a.late, field);
      this.lateInputs = [];
      this.presumed = [];
      this.current = next;
      this.ack = next.seq;
      this.repeats = 0;
      this.streak++;
      leadUs = Math.round((beat - next.at!) * 1000);
    } else if (this.ack > 0) {
      this.starved++;
      // The repeat stands in for the late input, a stall's worth at most.
      if (++this.repeats === 1) {
        this.runPresumes = this.streak >= 2;
        this.streak = 0;
      }
      if (this.runPresumes && this.repeats <= PRESUMED_TICKS_MAX) {
        this.ack++;
        this.presumed.push({ seq: this.ack, used: this.current });
      }
    }
    this.pos = stepHerder(this.pos, this.current.keys, this.current.yaw, field);
    return { pos: this.pos, ack: this.ack, queued: this.queue.length, leadUs };
  }
}

interface Run { corrections: number[]; starved: number; skipped: number; maxQueue: number; inputDelayMs: number; inputDelayP99Ms: number }

/** `seconds` of play: frames at `fps`, the room's ticks at 50 Hz (another phase), a link
 * each way. Returns the own-herder correction drawn in each frame after `warmupS`. */
function play(fps: number, oneWayMs: number, jitterMs: number, seconds: number, seed = 1, warmupS = 3, stall = 0): Run {
  const r = rng(seed);
  const up = new Link<Input>(oneWayMs, jitterMs, r, stall, 200);
  const down = new Link<Snap>(oneWayMs, jitterMs, r, stall, 200);
  const room = new Room();
  const pred = new Predictor(field);
  const clock = new InputClock(field.dt * 1000);
  pred.reconcile({ x: 0, y: 0 }, 0);
  let seq = 0;
  const frameMs = 1000 / fps;
  let nextFrame = 0;
  let nextTick = 7.3;
  const corrections: number[] = [];
  const sentAt = new Map<number, number>();
  const delays: number[] = [];
  let frameCorrection = 0;
  let maxQueue = 0;
  let appliedSeq = 0;
  for (let t = 0; t < seconds * 1000; t += 0.5) {
    for (const i of up.receive(t)) room.push(i, t);
    if (t >= nextTick) {
      nextTick += 20;
      const s = room.tick(t);
      if (s.ack !== appliedSeq && sentAt.has(s.ack) && t > warmupS * 1000) delays.push(t - sentAt.get(s.ack)!);
      appliedSeq = s.ack;
      maxQueue = t > warmupS * 1000 ? Math.max(maxQueue, s.queued) : maxQueue;
      down.send(t, s);
    }
    if (t >= nextFrame) {
      nextFrame += frameMs;
      for (const s of down.receive(t)) {
        const ahead = pred.reconcile(s.pos, s.ack, s.leadUs);
        if (ahead > 0) {
          seq = Math.max(seq, s.ack);
          clock.skip(ahead);
        }
        frameCorrection = Math.max(frameCorrection, pred.lastError);
        clock.observeLead(s.ack, s.leadUs, t);
      }
      const n = clock.due(t);
      for (let k = 0; k < n; k++) {
        // Held keys change every 0.7 s; the yaw turns all the time (mouse look).
        const phase = Math.floor(t / 700) % 3;
        const keys = phase === 0 ? KEY_W : phase === 1 ? KEY_W | KEY_D : 0;
        const input = { seq: ++seq, keys, yaw: t * 0.0011 };
        sentAt.set(seq, t);
        clock.sent(seq);
        up.send(t, input);
        pred.applyLocal(input);
      }
      if (t > warmupS * 1000) corrections.push(frameCorrection);
      frameCorrection = 0;
    }
  }
  delays.sort((a, b) => a - b);
  const q = (p: number) => delays[Math.min(delays.length - 1, Math.floor(delays.length * p))];
  return { corrections, starved: room.starved, skipped: room.skipped, maxQueue, inputDelayMs: q(0.5), inputDelayP99Ms: q(0.99) };
}

const over1cm = (c: number[]) => c.filter((x) => x > 0.01).length / c.length;

describe("prediction against a room that applies one input per tick", () => {
  for (const fps of [60, 20]) {
    it(`is never corrected on loopback at ${fps} fps`, () => {
      const run = play(fps, 0.2, 0, 20);
      expect(Math.max(...run.corrections)).toBeLessThan(1e-9);
      expect(run.skipped).toBe(0);
    });

    it(`is corrected in under 1 % of frames at 150 ms ± 20 ms at ${fps} fps`, () => {
      const run = play(fps, 75, 14, 40, 7, 8);
      expect(over1cm(run.corrections)).toBeLessThan(0.01);
      // The input clock keeps the room's queue shallow: input delay stays near the one-way delay.
      expect(run.maxQueue).toBeLessThanOrEqual(QUEUE_BOUND);
      expect(run.inputDelayMs).toBeLessThan(75 + 120);
    });
  }

  it("corrects only around stalls, never by more than the stalled motion", () => {
    const run = play(60, 75, 14, 40, 3, 8, 0.01);
    // A 200 ms stall moves the room 10 ticks of the last input ahead (0.5 m at 5 m/s) at most.
    expect(Math.max(...run.corrections)).toBeLessThan(0.5 + 1e-6);
    expect(over1cm(run.corrections)).toBeLessThan(0.05);
  });

  it("would be corrected in most frames if the room kept only the newest input per tick", () => {
    // The old room (one input per tick: the newest, acked) against the same client at 20 fps.
    const pred = new Predictor(field);
    pred.reconcile({ x: 0, y: 0 }, 0);
    let pos = { x: 0, y: 0 }, seq = 0, ack = 0, newest: Input | null = null, bad = 0, frames = 0;
    for (let t = 0; t < 5000; t += 50) {
      for (let k = 0; k < (t % 100 === 0 ? 3 : 2); k++) {
        newest = { seq: ++seq, keys: KEY_W, yaw: 0 };
        pred.applyLocal(newest);
      }
      for (let k = 0; k < 2; k++) {
        if (newest) ack = newest.seq;
        pos = stepHerder(pos, KEY_W, 0, field);
        pred.reconcile(pos, ack);
        if (pred.lastError > 0.01) bad++;
      }
      frames++;
    }
    expect(bad / frames).toBeGreaterThan(0.3);
  });
});

describe("InputClock", () => {
  it("sends one input per 20 ms at any frame rate, one ahead at the start, and caps a hitch", () => {
    const c = new InputClock(20);
    expect(c.due(0)).toBe(2);
    let n = 0;
    for (let t = 50; t <= 1000; t += 50) n += c.due(t);
    expect(n).toBe(50);
    expect(c.due(3000)).toBe(10); // a 2 s hitch is not caught up
  });

  /** Feeds `c` a lead per tick from `from` to `to` (ms): `lead(t)` in µs, acks counting on. */
  function feed(c: InputClock, from: number, to: number, lead: (t: number) => number, seq = { n: 0 }): void {
    for (let t = from; t < to; t += 20) {
      c.sent(++seq.n);
      c.observeLead(seq.n, lead(t), t);
    }
  }

  it("moves its phase until the smallest lead is near the margin, and no further", () => {
    const c = new InputClock(20);
    c.due(0);
    // Inputs arriving 30–46 ms early (a queue's depth): the clock shifts later, 2 ms at most
    // per snapshot, and the window's leads move with it, so it stops at the band.
    const seq = { n: 0 };
    feed(c, 0, 400, (t) => 30_000 + ((t / 20) % 5) * 4_000, seq);
    const min = c.minLead()!;
    expect(min).toBeGreaterThanOrEqual(c.margin - 2);
    expect(min).toBeLessThanOrEqual(c.margin + 8);
    expect(c.margin).toBe(4);
    // Inputs arriving just after the beat (still applied): shifted earlier at once.
    const before = c.due(400);
    feed(c, 400, 420, () => -1_000, seq);
    expect(c.minLead()!).toBeGreaterThan(-1);
    expect(c.due(420) + before).toBeGreaterThanOrEqual(1);
  });

  it("a lead reported for an input sent before a shift counts at the present phase", () => {
    const c = new InputClock(20);
    c.due(0);
    for (let s = 1; s <= 10; s++) c.sent(s); // ten in flight (a long round trip)
    // The first five say 40 ms: from the fifth (a window's worth) the clock shifts later by
    // 2 ms per snapshot, and the window's leads move with it.
    for (let s = 1; s <= 5; s++) c.observeLead(s, 40_000, s * 20);
    expect(c.minLead()!).toBeCloseTo(38, 6);
    // The sixth, sent before that shift, says 39 ms: at the present phase that is 37 ms (the
    // window's least, then shifted 2 ms more: 35), not 39 (which would leave 38, then 36).
    c.observeLead(6, 39_000, 120);
    expect(c.minLead()!).toBeCloseTo(35, 6);
  });

  it("a starvation widens the margin and shifts earlier; the margin narrows while nothing starves", () => {
    const c = new InputClock(20);
    c.due(0);
    const seq = { n: 0 };
    feed(c, 0, 200, () => 6_000, seq);
    expect(c.margin).toBe(4);
    // A stall: three starved ticks in a row (ack repeated, no lead).
    for (let t = 200; t < 260; t += 20) c.observeLead(seq.n, NO_LEAD, t);
    expect(c.margin).toBe(4 + 3 * 4);
    expect(c.minLead()!).toBeLessThan(0);
    // Nothing applied yet this trial (ack 0) says nothing.
    const m = c.margin;
    c.observeLead(0, NO_LEAD, 270);
    expect(c.margin).toBe(m);
    // 60 s of leads in the band: back to 4 ms, 1 ms per 10 s.
    feed(c, 300, 60_300, () => 1000 * (c.margin + 3), seq);
    expect(c.margin).toBe(10);
    feed(c, 60_300, 200_000, () => 1000 * (c.margin + 3), seq);
    expect(c.margin).toBe(4);
    // A reset (a new trial) keeps the margin the link needed, and forgets the leads.
    c.observeLead(seq.n, NO_LEAD, 200_020);
    c.reset();
    expect(c.margin).toBe(8);
    expect(c.minLead()).toBeNull();
  });
});
