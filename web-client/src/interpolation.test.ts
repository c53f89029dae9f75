import { describe, expect, it } from "vitest";
import { SnapshotBuffer, TickClock } from "./interpolation";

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
