import { describe, expect, it } from "vitest";
import { FOV_H_DEG, FOV_V_DEG, VIEW_ASPECT, verticalFov } from "./scene";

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
