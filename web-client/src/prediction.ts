// Client-side prediction of the participant's own herder, reconciled against the
// server's acknowledged input (Snapshot.acks). Pure: no DOM, no clock.

import type { FieldInfo } from "./protocol";

export const KEY_W = 1, KEY_A = 2, KEY_S = 4, KEY_D = 8;

export interface Pose { x: number; y: number }

export interface PendingInput { seq: number; keys: number; yaw: number }

/** Velocity of held keys at `speed`, the server's rule (SPEC §3): 5 m/s in any direction. */
export function velocity(keys: number, yaw: number, speed: number): Pose {
  const fwd = (keys & KEY_W ? 1 : 0) - (keys & KEY_S ? 1 : 0);
  const right = (keys & KEY_D ? 1 : 0) - (keys & KEY_A ? 1 : 0);
  const s = Math.sin(yaw), c = Math.cos(yaw);
  const x = s * fwd + c * right, y = c * fwd - s * right;
  const n = Math.hypot(x, y);
  return n > 0 ? { x: (x / n) * speed, y: (y / n) * speed } : { x: 0, y: 0 };
}

/** One tick of a human herder: move, then clamp inside the walls. */
export function stepHerder(p: Pose, keys: number, yaw: number, f: FieldInfo): Pose {
  const v = velocity(keys, yaw, f.human_speed);
  const hx = f.half_width - f.herder_radius, hy = f.half_depth - f.herder_radius;
  return {
    x: Math.min(hx, Math.max(-hx, p.x + v.x * f.dt)),
    y: Math.min(hy, Math.max(-hy, p.y + v.y * f.dt)),
  };
}

/** Keeps the inputs the server has not acknowledged and replays them on its state. */
export class Predictor {
  private pending: PendingInput[] = [];
  private server: Pose | null = null;
  private serverAck = 0;
  private predicted: Pose | null = null;
  /** Distance between the prediction before and after the last reconciliation, m. */
  lastError = 0;

  constructor(private field: FieldInfo) {}

  /** Forget everything (a new trial). */
  reset(): void {
    this.pending = [];
    this.server = null;
    this.serverAck = 0;
    this.predicted = null;
    this.lastError = 0;
  }

  /** A local tick with this input (also sent to the server with the same seq). */
  applyLocal(input: PendingInput): void {
    this.pending.push(input);
    if (this.predicted) this.predicted = stepHerder(this.predicted, input.keys, input.yaw, this.field);
  }

  /** The server's state of our herder after applying input `ack`. Older acks are ignored. */
  reconcile(pos: Pose, ack: number): void {
    if (this.server && ack < this.serverAck) return; // late or out-of-order snapshot
    this.server = pos;
    this.serverAck = ack;
    this.pending = this.pending.filter((i) => i.seq > ack);
    let p = pos;
    for (const i of this.pending) p = stepHerder(p, i.keys, i.yaw, this.field);
    if (this.predicted) this.lastError = Math.hypot(p.x - this.predicted.x, p.y - this.predicted.y);
    this.predicted = p;
  }

  /** Where our herder is now, as far as we know. */
  position(): Pose | null {
    return this.predicted;
  }

  /** Inputs sent and not yet acknowledged. */
  unacknowledged(): number {
    return this.pending.length;
  }
}
