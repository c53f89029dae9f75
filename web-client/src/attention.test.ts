import { describe, expect, it } from "vitest";
import { AttentionTracker } from "./attention";

describe("attention tracker", () => {
  it("measures hidden and blurred time, idle stretches and the frame rate of one trial", () => {
    const a = new AttentionTracker();
    a.begin(2, 1000, false, true);
    // 60 fps for 10 s, with inputs every 100 ms.
    let t = 1000;
    for (; t < 11_000; t += 1000 / 60) {
      a.frame(t);
      if (Math.floor(t) % 100 < 17) a.input(t);
    }
    // Hidden for 5 s: no frames; the first frame after does not count as a 5 s frame.
    a.visibility(true, 11_000);
    a.visibility(false, 16_000);
    a.focus(false, 16_000);
    a.focus(true, 17_500);
    a.pointerLockLost();
    for (t = 16_000; t < 20_000; t += 1000 / 30) a.frame(t);
    const r = a.end(2, 20_000, "azerty")!;
    expect(r.observed_s).toBeCloseTo(19, 6);
    expect(r.hidden_s).toBeCloseTo(5, 6);
    expect(r.hidden_count).toBe(1);
    expect(r.blur_s).toBeCloseTo(1.5, 6);
    expect(r.blur_count).toBe(1);
    expect(r.pointer_lock_lost).toBe(1);
    // No input from 11 s (the last at ~10.9 s) to the end.
    expect(r.longest_idle_s).toBeGreaterThan(9);
    expect(r.longest_idle_s).toBeLessThan(9.2);
    expect(r.fps_median).toBeCloseTo(60, 0);
    expect(r.fps_p5).toBeCloseTo(30, 0);
    expect(r.longest_frame_ms).toBeLessThan(34);
    expect(r.keyboard_layout).toBe("azerty");
    // Once per trial.
    expect(a.end(2, 20_100, "azerty")).toBeNull();
  });

  it("a trial that ends hidden counts to its end; another trial's end reports nothing", () => {
    const a = new AttentionTracker();
    a.begin(0, 0, true, false);
    expect(a.end(1, 3000, "qwerty")).toBeNull();
    const r = a.end(0, 3000, "qwerty")!;
    expect(r.hidden_s).toBeCloseTo(3, 6);
    expect(r.blur_s).toBeCloseTo(3, 6);
    expect(r.frames).toBe(0);
    expect(r.fps_median).toBe(0);
  });

  it("keeps a bounded sample of frames however long the trial", () => {
    const a = new AttentionTracker();
    a.begin(0, 0, false, true);
    for (let i = 0; i < 300_000; i++) a.frame(i * 4);
    const r = a.end(0, 1_200_000, "qwerty")!;
    expect(r.frames).toBe(299_999);
    expect(r.fps_median).toBeCloseTo(250, 6);
  });
});
