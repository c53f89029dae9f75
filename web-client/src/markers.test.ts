import { describe, expect, it } from "vitest";
import { edgeMarker } from "./markers";

describe("edgeMarker", () => {
  it("marks nothing in view, and an out-of-view cow at the edge it lies beyond", () => {
    expect(edgeMarker({ x: 0.2, y: -0.9, behind: false })).toBeNull();
    expect(edgeMarker({ x: 1, y: 1, behind: false })).toBeNull();
    // Far right, a little up: on the right edge, pointing right.
    const r = edgeMarker({ x: 3, y: 0.6, behind: false })!;
    expect(r.left).toBeCloseTo(0.97, 9);
    expect(r.top).toBeCloseTo((1 - 0.2 * 0.94) / 2, 9);
    expect(r.angle).toBeCloseTo(Math.atan2(0.94, 0.188), 9);
    // Below the view (at your feet, ahead): the bottom edge, pointing down.
    const d = edgeMarker({ x: 0, y: -2, behind: false })!;
    expect([d.left, d.top]).toEqual([0.5, 0.97]);
    expect(d.angle).toBeCloseTo(Math.PI, 9);
  });

  it("puts a cow behind the eye at the side to turn to", () => {
    const l = edgeMarker({ x: -0.01, y: 5, behind: true })!;
    expect([l.left, l.top]).toEqual([0.030000000000000027, 0.5]);
    expect(l.angle).toBeCloseTo(-Math.PI / 2, 9);
    expect(edgeMarker({ x: 4, y: -5, behind: true })!.left).toBeCloseTo(0.97, 9);
  });
});
