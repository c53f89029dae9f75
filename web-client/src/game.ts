// A participant's trial screen: input capture (pointer lock, W/A/S/D, mouse yaw and
// pitch), the 50 Hz local input loop with prediction, interpolation of everyone else,
// rendering, the HUD and the debug overlay.

import { Connection } from "./net";
import { INTERPOLATION_DELAY_TICKS, SnapshotBuffer, TickClock } from "./interpolation";
import { KEY_A, KEY_D, KEY_S, KEY_W, Predictor, velocity } from "./prediction";
import type { FieldInfo, HerderSlot, Phase, ServerMsg } from "./protocol";
import { FieldView } from "./scene";

const KEYS: Record<string, number> = { KeyW: KEY_W, KeyA: KEY_A, KeyS: KEY_S, KeyD: KEY_D };
const MOUSE_RAD_PER_PX = 0.0025;

/** What tests and the debug overlay read (window.__corral). */
export interface GameState {
  phase: Phase | "connecting";
  herder: number | null;
  trialIndex: number;
  nTrials: number;
  tick: number;
  resumed: boolean;
  own: { x: number; y: number } | null;
  yaw: number;
  targets: { x: number; y: number; vx: number; vy: number; contained: boolean }[];
  others: { x: number; y: number }[];
  frameMs: number[];
  lastOutcome: string | null;
  predictionErrorM: number;
}

export class Game {
  private view: FieldView | null = null;
  private conn: Connection;
  private field: FieldInfo | null = null;
  private predictor: Predictor | null = null;
  private buffer = new SnapshotBuffer();
  private clock = new TickClock();
  private keys = 0;
  private yaw = 0;
  private pitch = 0;
  private slots: HerderSlot[] = [];
  private nTargets = 0;
  private lastLocalTick = performance.now();
  private phaseLeft: number | null = null;
  private reason: string | null = null;
  private waitingFor: number[] = [];
  private debug = false;
  readonly state: GameState = {
    phase: "connecting", herder: null, trialIndex: 0, nTrials: 0, tick: 0, resumed: false, own: null, yaw: 0,
    targets: [], others: [], frameMs: [], lastOutcome: null, predictionErrorM: 0,
  };
  onFinished: (reason: string | null) => void = () => {};
  private abort = new AbortController();
  private stopped = false;

  constructor(private root: HTMLElement, wsUrl: string, token: string) {
    this.conn = new Connection(wsUrl, token);
    this.conn.onMessage = (m) => this.onMessage(m);
    this.conn.onStatus = (s, d) => {
      if (s === "refused") this.showOverlay(`The server refused this link: ${d}`);
      else if (s === "closed" && this.state.phase !== "finished") this.showOverlay("Connection lost — reconnecting…");
    };
    (window as unknown as { __corral: GameState }).__corral = this.state;
  }

  start(): void {
    this.root.innerHTML = `
      <div class="game">
        <canvas class="view"></canvas>
        <div class="hud">
          <div class="hud-trial"></div>
          <div class="hud-partner"></div>
          <div class="hud-hint">Click to look around · W A S D to move · F2 debug</div>
        </div>
        <div class="countdown"></div>
        <div class="overlay hidden"></div>
        <pre class="debug hidden"></pre>
      </div>`;
    const signal = this.abort.signal;
    window.addEventListener("keydown", (e) => this.onKey(e, true), { signal });
    window.addEventListener("keyup", (e) => this.onKey(e, false), { signal });
    window.addEventListener("blur", () => (this.keys = 0), { signal });
    const canvas = this.root.querySelector("canvas")!;
    canvas.addEventListener("click", () => canvas.requestPointerLock?.(), { signal });
    document.addEventListener("mousemove", (e) => {
      if (document.pointerLockElement !== canvas) return;
      this.yaw += e.movementX * MOUSE_RAD_PER_PX;
      this.pitch = Math.max(-1.2, Math.min(1.2, this.pitch - e.movementY * MOUSE_RAD_PER_PX));
    }, { signal });
    window.addEventListener("resize", () => this.view?.resize(window.innerWidth, window.innerHeight), { signal });
    this.conn.connect();
    requestAnimationFrame((t) => this.frame(t));
  }

  private onKey(e: KeyboardEvent, down: boolean): void {
    if (e.code === "F2" && down) {
      this.debug = !this.debug;
      this.root.querySelector(".debug")!.classList.toggle("hidden", !this.debug);
      e.preventDefault();
      return;
    }
    const k = KEYS[e.code];
    if (!k) return;
    this.keys = down ? this.keys | k : this.keys & ~k;
    e.preventDefault();
  }

  private onMessage(m: ServerMsg): void {
    switch (m.type) {
      case "welcome": {
        this.field = m.field;
        this.state.herder = m.herder;
        this.state.nTrials = m.n_trials;
        this.state.resumed = m.resumed;
        if (!this.view) {
          this.view = new FieldView(this.root.querySelector("canvas")!, m.field);
          this.view.resize(window.innerWidth, window.innerHeight);
        }
        this.predictor = new Predictor(m.field);
        this.hideOverlay();
        break;
      }
      case "trial_start": {
        this.slots = m.herders;
        this.nTargets = m.n_targets;
        this.state.trialIndex = m.trial_index;
        this.state.nTrials = m.n_trials;
        this.buffer.clear();
        this.clock.reset();
        this.predictor?.reset();
        this.view?.setCounts(m.n_targets, m.herders.length);
        this.renderHud();
        break;
      }
      case "snapshot": {
        this.state.tick = m.tick;
        this.state.phase = m.phase;
        this.phaseLeft = m.phase_left_s;
        this.state.targets = m.targets;
        if (this.view && this.nTargets !== m.targets.length) {
          this.nTargets = m.targets.length;
          this.view.setCounts(m.targets.length, m.herders.length);
        }
        const values: number[] = [];
        for (const t of m.targets) values.push(t.x, t.y, t.vx, t.vy);
        for (const h of m.herders) values.push(h.x, h.y);
        this.buffer.push({ tick: m.tick, values });
        this.clock.observe(m.tick, performance.now());
        const me = this.state.herder;
        if (me !== null && this.predictor) {
          const h = m.herders[me];
          if (this.predictor.position() === null) this.yaw = h.heading;
          this.predictor.reconcile({ x: h.x, y: h.y }, m.acks[me]);
          this.state.predictionErrorM = this.predictor.lastError;
        }
        this.renderHud();
        break;
      }
      case "phase_changed": {
        this.state.phase = m.phase;
        this.reason = m.reason;
        this.waitingFor = m.waiting_for;
        this.phaseLeft = m.seconds_left;
        if (m.phase === "finished") this.onFinished(m.reason);
        this.renderHud();
        break;
      }
      case "trial_end":
        this.state.lastOutcome = m.outcome;
        break;
      case "error":
        if (!m.fatal) console.warn("server:", m.message);
        break;
    }
  }

  /** The 50 Hz input loop runs inside the frame loop: one input per elapsed tick. */
  private localTicks(now: number): void {
    const dtMs = (this.field?.dt ?? 0.02) * 1000;
    let n = Math.floor((now - this.lastLocalTick) / dtMs);
    if (n > 10) {
      this.lastLocalTick = now - 10 * dtMs;
      n = 10;
    }
    for (let i = 0; i < n; i++) {
      this.lastLocalTick += dtMs;
      if (this.state.phase !== "running" || this.state.herder === null || !this.predictor) continue;
      const seq = this.conn.sendInput(this.keys, this.yaw);
      this.predictor.applyLocal({ seq, keys: this.keys, yaw: this.yaw });
    }
  }

  /** Leaves the game screen: no more frames, listeners or connection. */
  stop(): void {
    this.stopped = true;
    this.abort.abort();
    this.conn.close();
    if (document.pointerLockElement) document.exitPointerLock();
    this.view?.renderer.dispose();
  }

  private frame(now: number): void {
    if (this.stopped) return;
    const started = performance.now();
    this.localTicks(now);
    if (this.view && this.field) {
      const renderTick = this.clock.now(now);
      const values = renderTick === null ? null : this.buffer.sampleAt(renderTick - INTERPOLATION_DELAY_TICKS);
      const nT = this.nTargets;
      if (values) {
        for (let i = 0; i < nT; i++) this.view.placeCow(i, values[4 * i], values[4 * i + 1], values[4 * i + 2], values[4 * i + 3]);
        const others: { x: number; y: number }[] = [];
        for (let h = 0; h < this.slots.length; h++) {
          const x = values[4 * nT + 2 * h], y = values[4 * nT + 2 * h + 1];
          this.view.placeHerder(h, x, y, h !== this.state.herder);
          if (h !== this.state.herder) others.push({ x, y });
        }
        this.state.others = others;
      }
      // Own herder: the prediction, advanced by the part of a tick already elapsed with
      // the keys held now, so a key press shows in the very next frame.
      const p = this.predictor?.position();
      if (p) {
        const frac = this.state.phase === "running" ? Math.min(1, (now - this.lastLocalTick) / (this.field.dt * 1000)) : 0;
        const v = velocity(this.keys, this.yaw, this.field.human_speed);
        const x = p.x + v.x * this.field.dt * frac, y = p.y + v.y * this.field.dt * frac;
        this.state.own = { x, y };
        this.view.setEye(x, y, this.yaw, this.pitch);
      }
      this.state.yaw = this.yaw;
      this.view.render();
    }
    const ft = performance.now() - started;
    this.state.frameMs.push(ft);
    if (this.state.frameMs.length > 600) this.state.frameMs.shift();
    if (this.debug) this.renderDebug(ft);
    requestAnimationFrame((t) => this.frame(t));
  }

  private renderDebug(ft: number): void {
    const s = this.conn.stats();
    const frames = this.state.frameMs;
    const mean = frames.reduce((a, b) => a + b, 0) / Math.max(1, frames.length);
    this.root.querySelector(".debug")!.textContent =
      `RTT        ${s.rttMs === null ? "–" : s.rttMs.toFixed(1) + " ms"}\n` +
      `snapshots  ${s.snapshotsPerS} /s\n` +
      `pred. err  ${(this.state.predictionErrorM * 100).toFixed(1)} cm\n` +
      `unacked    ${this.predictor?.unacknowledged() ?? 0}\n` +
      `frame      ${ft.toFixed(2)} ms (mean ${mean.toFixed(2)})\n` +
      `tick       ${this.state.tick}`;
  }

  private renderHud(): void {
    const q = (s: string) => this.root.querySelector(s) as HTMLElement;
    q(".hud-trial").textContent = this.state.nTrials ? `Trial ${this.state.trialIndex + 1} of ${this.state.nTrials}` : "";
    const me = this.state.herder;
    const partner = this.slots.find((_, i) => i !== me);
    let ptext = "Alone";
    if (partner) {
      const i = this.slots.indexOf(partner);
      ptext = partner.kind === "artificial" ? "Partner: artificial herder" : this.waitingFor.includes(i) ? "Partner: disconnected" : "Partner: connected";
    }
    q(".hud-partner").textContent = ptext;
    const cd = q(".countdown");
    const left = this.phaseLeft ?? 0;
    cd.textContent = this.state.phase === "countdown" ? String(Math.ceil(left)) : "";
    switch (this.state.phase) {
      case "paused":
        this.showOverlay(`Paused: ${this.reason === "seat_disconnected" ? "your partner lost their connection" : this.reason ?? ""}.<br>Waiting ${Math.ceil(left)} s for them to come back.`);
        break;
      case "inter_trial":
        this.showOverlay(`Trial complete${this.state.lastOutcome === "timeout" ? " (time is up)" : ""}.<br>Next trial in ${Math.ceil(left)} s.`);
        break;
      case "lobby":
        this.showOverlay("Waiting for your partner to join…");
        break;
      case "finished":
        this.showOverlay(this.reason === "all_trials_done" ? "All trials done — thank you!" : `The session ended (${this.reason ?? "finished"}).`);
        break;
      default:
        this.hideOverlay();
    }
  }

  private showOverlay(html: string): void {
    const o = this.root.querySelector(".overlay") as HTMLElement | null;
    if (!o) return;
    o.innerHTML = html;
    o.classList.remove("hidden");
  }

  private hideOverlay(): void {
    this.root.querySelector(".overlay")?.classList.add("hidden");
  }
}
