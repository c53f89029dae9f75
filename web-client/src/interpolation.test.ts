import { describe, expect, it } from "vitest";
import { AdaptiveDelay, SnapshotBuffer, TickClock, timelineTick } from "./interpolation";

describe("SnapshotBuffer", () => {
  it("interpolates between the snapshots around a tick", () => {
    const b = new SnapshotBuffer();
    b.push({ tick: 10, values: [0, 10] });
    b.push({ tick: 12, values: [2, 14] });
    expect(b.sampleAt(11)).toEqual([1, 12]);
    expect(b.sampleAt(11.5)).toEqual([1.5, 13]);
  });

  it("slots out-of-order snapshots in and drops duplicates", () => {
    const b = new SnapshotBuffer();
    expect(b.push({ tick: 10, values: [0] })).toBe(true);
    expect(b.push({ tick: 13, values: [3] })).toBe(true);
    expect(b.push({ tick: 11, values: [1] })).toBe(true); // out of order
    expect(b.push({ tick: 11, values: [99] })).toBe(false); // duplicate
    expect(b.size()).toBe(3);
    expect(b.newestTick()).toBe(13);
    expect(b.sampleAt(10.5)).toEqual([0.5]);
    expect(b.sampleAt(12)).toEqual([2]);
  });

  it("drops snapshots older than what was already drawn", () => {
    const b = new SnapshotBuffer();
    b.push({ tick: 20, values: [0] });
    b.push({ tick: 22, values: [2] });
    b.sampleAt(21.5);
    expect(b.push({ tick: 19, values: [-1] })).toBe(false); // too late to matter
    expect(b.push({ tick: 21, values: [1] })).toBe(true); // still ahead of what was drawn
    expect(b.sampleAt(21.5)).toEqual([1.5]);
  });

  it("holds the ends instead of extrapolating", () => {
    const b = new SnapshotBuffer();
    b.push({ tick: 5, values: [5] });
    b.push({ tick: 6, values: [6] });
    expect(b.sampleAt(2)).toEqual([5]);
    expect(b.sampleAt(9)).toEqual([6]);
  });

  it("keeps a bounded history", () => {
    const b = new SnapshotBuffer(4);
    for (let t = 0; t < 10; t++) b.push({ tick: t, values: [t] });
    expect(b.size()).toBe(4);
    expect(b.sampleAt(0)).toEqual([6]);
  });
});

describe("TickClock", () => {
  it("advances between snapshots and follows the earliest arrivals", () => {
    const c = new TickClock(20);
    c.observe(100, 1000);
    expect(c.now(1010)).toBeCloseTo(100.5);
    c.observe(101, 1030); // 10 ms late: does not pull the clock back much
    expect(c.now(1030)!).toBeGreaterThan(101.4);
    c.observe(103, 1060); // early: jumps forward
    expect(c.now(1060)).toBeCloseTo(103);
  });
});

describe("the trial's first frames", () => {
  /** A trial's snapshots through a jittery link (a countdown of `countdown` ticks, then the
   * partner walking at 5 m/s from tick 1), drawn at 60 fps from the first running arrival:
   * how many of the first second's frames show the moving partner where the frame before did. */
  function frozenFrames(learnInCountdown: boolean): { frozen: number; frames: number } {
    const dt = 0.02, dtMs = 20, countdown = 100;
    let seed = 7;
    const rand = () => ((seed = (seed * 1103515245 + 12345) % 2 ** 31) / 2 ** 31);
    const arrivals: { at: number; phase: "countdown" | "running"; tick: number; left: number | null; x: number }[] = [];
    for (let k = 0; k < countdown + 60; k++) {
      const running = k >= countdown;
      const tick = running ? k - countdown : 0;
      // 75 ms one way, ±50 ms of jitter, in order (TCP).
      const at = Math.max(k * dtMs + 75 + 100 * (rand() - 0.5), arrivals.length ? arrivals[arrivals.length - 1].at : 0);
      arrivals.push({ at, phase: running ? "running" : "countdown", tick, left: running ? null : (countdown - k) * dt, x: running ? tick * 0.1 : 0 });
    }
    const buffer = new SnapshotBuffer(), clock = new TickClock(dtMs), delay = new AdaptiveDelay();
    let next = 0, last: number | null = null, frozen = 0, frames = 0, start: number | null = null;
    for (let now = 0; now < (countdown + 60) * dtMs + 200; now += 1000 / 60) {
      while (next < arrivals.length && arrivals[next].at <= now) {
        const a = arrivals[next++];
        const t = learnInCountdown ? timelineTick(a.phase, a.tick, a.left, dt) : a.phase === "running" ? a.tick : null;
        if (a.phase === "running" && start === null) start = now;
        if (t === null) continue;
        buffer.push({ tick: t, values: [a.x] });
        delay.observe(clock.observe(t, now), now);
      }
      if (start === null) continue;
      const r = clock.now(now)! - delay.advance(1000 / 60 / dtMs);
      const x = buffer.sampleAt(r)![0];
      frames++;
      // The newest snapshot shows the partner moving from tick 1 on.
      if (last !== null && x === last && (buffer.newestTick() ?? 0) >= 1) frozen++;
      last = x;
    }
    return { frozen, frames };
  }

  it("the countdown teaches the clock: the partner moves within a few frames of the start", () => {
    const learnt = frozenFrames(true);
    expect(learnt.frames).toBeGreaterThan(60);
    // The render runs `delay` ticks (3-5 here) behind: a few frames show tick 0 still.
    expect(learnt.frozen).toBeLessThanOrEqual(5);
    // What the countdown's snapshots save: the clock learnt from the first running one.
    expect(frozenFrames(false).frozen).toBeGreaterThan(learnt.frozen);
  });

  it("places countdown snapshots before tick 0 and ignores the phases where the world stands still", () => {
    expect(timelineTick("countdown", 0, 1.0, 0.02)).toBe(-50);
    expect(timelineTick("countdown", 0, 0.02, 0.02)).toBe(-1);
    expect(timelineTick("running", 0, null, 0.02)).toBe(0);
    expect(timelineTick("running", 812, null, 0.02)).toBe(812);
    for (const p of ["lobby", "paused", "inter_trial", "finished"] as const) expect(timelineTick(p, 40, 3.0, 0.02)).toBeNull();
  });
});
