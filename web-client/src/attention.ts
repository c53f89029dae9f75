// Whether the participant was paying attention during a trial, as the page can tell:
// time with the tab hidden, window blur, pointer lock lost, the longest stretch without
// input, the frame rate. Measured from the trial's first running frame to its end and
// sent once after the trial (`attention`, protocol 2.1), as jsPsych records blur/focus
// per trial. Pure: every call takes the time (performance.now(), ms), so Vitest drives it.

import type { AttentionReport } from "./protocol";

/** Frame durations kept per trial (a 180 s trial at 144 fps is 26k): beyond, every other. */
const MAX_FRAMES = 65_536;

export class AttentionTracker {
  private trial: number | null = null;
  private startedAt = 0;
  private hiddenSince: number | null = null;
  private hiddenMs = 0;
  private hiddenCount = 0;
  private blurSince: number | null = null;
  private blurMs = 0;
  private blurCount = 0;
  private lockLost = 0;
  private lastInput = 0;
  private longestIdleMs = 0;
  private lastFrame: number | null = null;
  private frameMs: number[] = [];
  private frames = 0;
  private stride = 1;

  /** The trial being watched, if any. */
  get watching(): number | null {
    return this.trial;
  }

  /** The trial's first running frame: starts over for `trial`. */
  begin(trial: number, now: number, hidden: boolean, focused: boolean): void {
    this.trial = trial;
    this.startedAt = now;
    this.hiddenSince = hidden ? now : null;
    this.hiddenMs = 0;
    this.hiddenCount = 0;
    this.blurSince = focused ? null : now;
    this.blurMs = 0;
    this.blurCount = 0;
    this.lockLost = 0;
    this.lastInput = now;
    this.longestIdleMs = 0;
    this.lastFrame = null;
    this.frameMs = [];
    this.frames = 0;
    this.stride = 1;
  }

  /** The tab was hidden or shown (`visibilitychange`). */
  visibility(hidden: boolean, now: number): void {
    // The frame that spans a hidden stretch is not a frame the participant saw.
    this.lastFrame = null;
    if (this.trial === null) return;
    if (hidden && this.hiddenSince === null) {
      this.hiddenSince = now;
      this.hiddenCount++;
    } else if (!hidden && this.hiddenSince !== null) {
      this.hiddenMs += now - this.hiddenSince;
      this.hiddenSince = null;
    }
  }

  /** The window lost or regained focus (`blur` / `focus`). */
  focus(focused: boolean, now: number): void {
    if (this.trial === null) return;
    if (!focused && this.blurSince === null) {
      this.blurSince = now;
      this.blurCount++;
    } else if (focused && this.blurSince !== null) {
      this.blurMs += now - this.blurSince;
      this.blurSince = null;
    }
  }

  /** Mouse look ended while the trial ran (`pointerlockchange` to none). */
  pointerLockLost(): void {
    if (this.trial !== null) this.lockLost++;
  }

  /** A key or mouse input. */
  input(now: number): void {
    if (this.trial === null) return;
    this.longestIdleMs = Math.max(this.longestIdleMs, now - this.lastInput);
    this.lastInput = now;
  }

  /** A frame was drawn. */
  frame(now: number): void {
    if (this.trial === null) return;
    if (this.lastFrame !== null) {
      this.frames++;
      if (this.frames % this.stride === 0) this.frameMs.push(now - this.lastFrame);
      if (this.frameMs.length >= MAX_FRAMES) {
        this.frameMs = this.frameMs.filter((_, i) => i % 2 === 0);
        this.stride *= 2;
      }
    }
    this.lastFrame = now;
  }

  /** The trial ended: the report of `trial` (null when this page did not watch it). */
  end(trial: number, now: number, layout: string): AttentionReport | null {
    if (this.trial !== trial) return null;
    this.visibility(false, now);
    this.focus(true, now);
    this.input(now);
    const sorted = this.frameMs.slice().sort((a, b) => a - b);
    const at = (q: number) => sorted[Math.min(sorted.length - 1, Math.floor(q * sorted.length))];
    const fps = (ms: number | undefined) => (ms && ms > 0 ? Math.min(1000, 1000 / ms) : 0);
    this.trial = null;
    const s = (ms: number) => Math.max(0, ms) / 1000;
    return {
      observed_s: s(now - this.startedAt),
      hidden_s: s(this.hiddenMs),
      hidden_count: this.hiddenCount,
      blur_s: s(this.blurMs),
      blur_count: this.blurCount,
      pointer_lock_lost: this.lockLost,
      longest_idle_s: s(this.longestIdleMs),
      frames: this.frames,
      fps_median: sorted.length ? fps(at(0.5)) : 0,
      // The 5th percentile of the frame rate is the 95th of the frame time.
      fps_p5: sorted.length ? fps(at(0.95)) : 0,
      longest_frame_ms: sorted.length ? sorted[sorted.length - 1] : 0,
      keyboard_layout: layout,
    };
  }
}
