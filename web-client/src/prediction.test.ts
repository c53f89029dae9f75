import { describe, expect, it } from "vitest";
import { InputClock, KEY_A, KEY_D, KEY_S, KEY_W, Predictor, amendStep, stepHerder, velocity } from "./prediction";
import { NO_LEAD, type FieldInfo } from "./protocol";

const field: FieldInfo = { half_width: 60, half_depth: 45, cz_radius: 4, dt: 0.02, human_speed: 5, herder_radius: 0.5 };

describe("velocity", () => {
  it("is 5 m/s along the yaw, diagonals included", () => {
    const f = velocity(KEY_W, Math.PI / 2, 5);
    expect(f.x).toBeCloseTo(5);
    expect(f.y).toBeCloseTo(0);
    const d = velocity(KEY_W | KEY_D, 0, 5);
    expect(Math.hypot(d.x, d.y)).toBeCloseTo(5);
    expect(d.x).toBeGreaterThan(0);
    expect(d.y).toBeGreaterThan(0);
    expect(velocity(KEY_W | KEY_S, 0, 5)).toEqual({ x: 0, y: 0 });
    const l = velocity(KEY_A, 0, 5);
    expect(l.x).toBeCloseTo(-5);
  });
  it("stops at the walls", () => {
    let p = { x: 59, y: 0 };
    for (let i = 0; i < 100; i++) p = stepHerder(p, KEY_W, Math.PI / 2, field);
    expect(p.x).toBe(59.5);
  });
});

describe("Predictor", () => {
  it("replays unacknowledged inputs on the server state", () => {
    const pr = new Predictor(field);
    pr.reconcile({ x: 0, y: 0 }, 0);
    for (let seq = 1; seq <= 10; seq++) pr.applyLocal({ seq, keys: KEY_W, yaw: 0 });
    expect(pr.position()!.y).toBeCloseTo(1.0);
    // The server has applied 4 of them: 0.4 m; 6 are replayed on top.
    pr.reconcile({ x: 0, y: 0.4 }, 4);
    expect(pr.unacknowledged()).toBe(6);
    expect(pr.position()!.y).toBeCloseTo(1.0);
    expect(pr.lastError).toBeCloseTo(0);
  });

  it("corrects towards the server when it disagrees", () => {
    const pr = new Predictor(field);
    pr.reconcile({ x: 0, y: 0 }, 0);
    for (let seq = 1; seq <= 5; seq++) pr.applyLocal({ seq, keys: KEY_W, yaw: 0 });
    // The server says we were stopped by something (e.g. a wall): 0.1 m only.
    pr.reconcile({ x: 0, y: 0.1 }, 5);
    expect(pr.position()!.y).toBeCloseTo(0.1);
    expect(pr.lastError).toBeCloseTo(0.4);
    expect(pr.unacknowledged()).toBe(0);
  });

  it("ignores a late snapshot with an older ack", () => {
    const pr = new Predictor(field);
    pr.reconcile({ x: 0, y: 0 }, 0);
    for (let seq = 1; seq <= 6; seq++) pr.applyLocal({ seq, keys: KEY_D, yaw: 0 });
    pr.reconcile({ x: 0.4, y: 0 }, 4);
    const before = pr.position()!;
    pr.reconcile({ x: 0.2, y: 0 }, 2); // arrives late
    expect(pr.position()).toEqual(before);
    expect(pr.unacknowledged()).toBe(2);
  });

  it("takes the steps the room played before our inputs were sent, and says how many", () => {
    const pr = new Predictor(field);
    pr.reconcile({ x: 0, y: 0 }, 0);
    for (let seq = 1; seq <= 3; seq++) pr.applyLocal({ seq, keys: KEY_W, yaw: 0 });
    // The room's ack is 5: it repeated input 3 for the ticks of 4 and 5 (0.5 m), which
    // this page had not sent yet. Nothing is corrected; 4 and 5 are to be skipped.
    expect(pr.reconcile({ x: 0, y: 0.5 }, 5, NO_LEAD)).toBe(2);
    expect(pr.lastError).toBeCloseTo(0, 9);
    expect(pr.position()!.y).toBeCloseTo(0.5);
    pr.applyLocal({ seq: 6, keys: KEY_W, yaw: 0 });
    expect(pr.reconcile({ x: 0, y: 0.6 }, 6)).toBe(0);
    expect(pr.lastError).toBeCloseTo(0, 9);
    // Inputs in flight are not ahead: an ack within them is an ordinary one.
    pr.applyLocal({ seq: 7, keys: KEY_W, yaw: 0 });
    pr.applyLocal({ seq: 8, keys: KEY_W, yaw: 0 });
    expect(pr.reconcile({ x: 0, y: 0.7 }, 7)).toBe(0);
  });

  it("adds the amend the room will make for a late input until the room has made it", () => {
    const pr = new Predictor(field);
    pr.reconcile({ x: 0, y: 0 }, 0);
    const w = { seq: 1, keys: KEY_W, yaw: 0 }, d = { seq: 2, keys: KEY_D, yaw: 0 };
    pr.applyLocal(w);
    pr.reconcile({ x: 0, y: 0.1 }, 1, 3_000);
    pr.applyLocal(d);
    pr.applyLocal({ seq: 3, keys: KEY_D, yaw: 0 });
    // Input 2 was late: the room repeated 1 (forward) for its tick, and will amend it.
    pr.reconcile({ x: 0, y: 0.2 }, 2, NO_LEAD);
    expect(pr.lastError).toBeCloseTo(0, 9);
    // 2 came, was amended, and 3 applied: (0.2, 0.1).
    const now = stepHerder(amendStep({ x: 0, y: 0.2 }, w, d, field), KEY_D, 0, field);
    expect(now.x).toBeCloseTo(0.2, 9);
    expect(now.y).toBeCloseTo(0.1, 9);
    pr.reconcile(now, 3, 5_000);
    expect(pr.lastError).toBeCloseTo(0, 9);
    // Without the amend's lead the room's position would read as a 14 cm correction.
    const naive = new Predictor(field);
    naive.reconcile({ x: 0, y: 0 }, 0);
    naive.applyLocal(w);
    naive.applyLocal(d);
    naive.reconcile({ x: 0, y: 0.2 }, 2, 0);
    expect(naive.lastError).toBeCloseTo(Math.hypot(0.1, 0.1), 9);
  });

  it("the input clock skips the ticks the room played, keeping its phase", () => {
    const c = new InputClock(20);
    expect(c.due(0)).toBe(2); // ticks at -20 and 0; the next is due at 20
    c.skip(2);
    expect(c.due(50)).toBe(0); // 20 and 40 were played: the next is due at 60
    expect(c.due(60)).toBe(1);
    expect(c.fraction(70)).toBeCloseTo(0.5);
  });

  it("resets between trials", () => {
    const pr = new Predictor(field);
    pr.reconcile({ x: 3, y: 3 }, 9);
    pr.reset();
    expect(pr.position()).toBeNull();
    pr.reconcile({ x: -1, y: 2 }, 0);
    expect(pr.position()).toEqual({ x: -1, y: 2 });
  });
});
