import { describe, expect, it } from "vitest";
import { COW_HEIGHT, COW_MAX_SCALE, COW_MIN_VIEW_SHARE, FOV_H_DEG, FOV_V_DEG, VIEW_ASPECT, cowScale, verticalFov } from "./scene";

const horizontal = (vDeg: number, aspect: number) => (2 * Math.atan(Math.tan((vDeg * Math.PI) / 360) * aspect) * 180) / Math.PI;

describe("the view fills any window with at least the thesis' 97.6 x 60 degrees", () => {
  it("keeps 97.6 degrees across a window narrower than the thesis' view", () => {
    for (const aspect of [16 / 9, 4 / 3, 1, 9 / 16]) {
      const v = verticalFov(aspect);
      expect(horizontal(v, aspect)).toBeCloseTo(FOV_H_DEG, 9);
      expect(v).toBeGreaterThanOrEqual(FOV_V_DEG);
    }
    expect(verticalFov(16 / 9)).toBeCloseTo(65.45, 1);
  });

  it("keeps 60 degrees up a wider one, and is the thesis' view at its own shape", () => {
    expect(verticalFov(VIEW_ASPECT)).toBeCloseTo(FOV_V_DEG, 9);
    expect(horizontal(verticalFov(VIEW_ASPECT), VIEW_ASPECT)).toBeCloseTo(FOV_H_DEG, 9);
    expect(verticalFov(3)).toBe(FOV_V_DEG);
    expect(horizontal(verticalFov(3), 3)).toBeGreaterThan(FOV_H_DEG);
  });
});

describe("a far cow stays readable", () => {
  /** The share of the view's height a cow of `scale` fills at `d` m, seen `fov` degrees high. */
  const share = (d: number, fov: number, scale: number) => (COW_HEIGHT * scale) / (2 * d * Math.tan((fov * Math.PI) / 360));

  it("is at least 1/30 of the view's height at 60 m (24 px of 720) in any window", () => {
    for (const aspect of [VIEW_ASPECT, 16 / 9, 4 / 3]) {
      const fov = verticalFov(aspect);
      expect(share(60, fov, 1)).toBeLessThan(COW_MIN_VIEW_SHARE); // true size: 8-14 px of 720
      expect(share(60, fov, cowScale(60, fov)) * 720).toBeGreaterThanOrEqual(24 - 1e-9);
    }
    // A square window is 97.6 degrees high: three times the true size, 20 px of 720.
    expect(cowScale(60, verticalFov(1))).toBe(COW_MAX_SCALE);
    expect(share(60, verticalFov(1), COW_MAX_SCALE) * 720).toBeGreaterThan(20);
    expect(cowScale(60, FOV_V_DEG)).toBeCloseTo(1.78, 2);
  });

  it("keeps its true size near the eye and grows at most threefold", () => {
    for (const d of [0, 1, 10, 30, 33]) expect(cowScale(d, FOV_V_DEG)).toBe(1);
    expect(cowScale(40, FOV_V_DEG)).toBeGreaterThan(1);
    expect(cowScale(200, FOV_V_DEG)).toBe(COW_MAX_SCALE);
    // Never smaller with distance.
    let last = 1;
    for (let d = 0; d <= 150; d += 0.5) {
      const s = cowScale(d, 65);
      expect(s).toBeGreaterThanOrEqual(last);
      last = s;
    }
  });
});
