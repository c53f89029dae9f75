// A participant's trial screen: input capture (pointer lock, W/A/S/D, mouse yaw and
// pitch), the local input loop (one input per room tick) with prediction, interpolation of everyone else,
// rendering, the HUD and the debug overlay.

import { Connection } from "./net";
import { AdaptiveDelay, EXTRAPOLATION_TICKS, SnapshotBuffer, TickClock, timelineTick } from "./interpolation";
import { InputClock, KEY_A, KEY_D, KEY_S, KEY_W, Predictor, velocity } from "./prediction";
import { NO_LEAD, type FieldInfo, type HerderSlot, type Phase, type ServerMsg } from "./protocol";
import { FieldView } from "./scene";
import { esc } from "./html";
import { keysText, layoutName, learnKey } from "./keys";
import { AttentionTracker } from "./attention";
import { edgeMarker } from "./markers";

/** What the participant's pages hand the trial screen: the study's words (in the
 * participant's language) and its break text. */
export interface HudOptions {
  strings?: { [key in string]?: string };
  /** Shown during the longer breaks (rendered HTML). */
  breakHtml?: string;
}

/** The HUD's words in English (a study gives its own through [`HudOptions`]). */
const HUD_WORDS: Record<string, string> = {
  hud_trial: "Trial {k} of {n}",
  hud_time: "Time left {time}",
  hud_cows: "Cows in the zone: {k} of {n}",
  hud_alone: "Alone",
  hud_partner_aa: "Partner: artificial herder (blue)",
  hud_partner_human: "Partner: connected (blue)",
  hud_partner_away: "Partner: disconnected",
  notice_title: "Message from the researchers:",
  label_partner: "partner",
  label_partner_aa: "partner",
  label_partner_away: "partner (away)",
  hud_hint: "Click to look around · {keys} to move",
  hud_starting: "Starting in {s}",
  hud_paused_partner: "Paused: your partner lost their connection.",
  hud_paused_hidden: "Paused: your partner switched to another tab or window.",
  hud_partner_replaced: "Your partner did not come back. An artificial (computer-controlled) herder takes their place for the rest of the trials.",
  hud_paused: "Paused.",
  hud_paused_wait: "Waiting {s} s for them to come back.",
  hud_trial_done: "Trial complete.",
  hud_time_up: "Time is up.",
  hud_next: "Next trial in {s} s.",
  hud_break: "Break: the next trial starts in {s} s.",
  hud_waiting_partner: "Waiting for your partner to join…",
  hud_all_done: "All trials done — thank you!",
  hud_ended: "The session ended.",
  seat_elsewhere: "This study is open in another tab, window or device. Please continue there. If you closed it, this page takes over within a few seconds.",
  replaced: "This study was continued in another tab, window or device. Please continue there.",
  connection_lost: "Connection lost — reconnecting…",
  error_title: "Something went wrong",
};

/** m:ss */
function clock(s: number): string {
  const t = Math.max(0, Math.ceil(s));
  return `${Math.floor(t / 60)}:${String(t % 60).padStart(2, "0")}`;
}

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
  /** Off-screen cow markers shown in the latest frame (0 unless the block asks for them). */
  markersShown: number;
  /** How the other herders are drawn: their label and whether greyed (away). */
  partners: { herder: number; label: string; away: boolean }[];
  /** Netcode measurements per drawn frame (the last few thousand; tests and the overlay). */
  net: NetTrace;
}

/** Per frame: the own-herder correction drawn in it (m), whether the partner was drawn
 * frozen (its drawn position unchanged while it moves), and counters. */
export interface NetTrace {
  corrections: number[];
  partnerFrozen: boolean[];
  frameAt: number[];
  queue: number | null;
  /** The input clock's smallest lead over its window, ms (how early our inputs arrive). */
  minLead: number | null;
  /** The lead it aims at, ms. */
  margin: number;
  starvedSeen: number;
  reconnects: number;
  /** Interpolation delay now, ticks. */
  delayTicks: number;
  /** Snapshots buffered ahead of the drawn moment, ticks (negative: extrapolating). */
  bufferTicks: number;
  /** Per frame (as `frameAt`): `bufferTicks` then, to tell a dry buffer from a still partner. */
  bufferAt: number[];
  /** The trial's tick that applied our first input (1: its first step), null before. */
  firstInputTick: number | null;
}

/** Most ticks before a countdown's end that inputs start (`Game.inputsFlow`). */
export const COUNTDOWN_INPUT_TICKS_MAX = 10;

export class Game {
  private view: FieldView | null = null;
  private conn: Connection;
  private field: FieldInfo | null = null;
  private predictor: Predictor | null = null;
  private buffer = new SnapshotBuffer();
  /** From the welcome on (the room's tick length is in its `FieldInfo`). */
  private clock: TickClock | null = null;
  private keys = 0;
  private yaw = 0;
  private pitch = 0;
  private slots: HerderSlot[] = [];
  private nTargets = 0;
  private inputClock: InputClock | null = null;
  private delay = new AdaptiveDelay();
  private prevTick = -1;
  private lastFrame = performance.now();
  private frameCorrection = 0;
  private lastPartner: { x: number; y: number }[] = [];
  private phaseLeft: number | null = null;
  private reason: string | null = null;
  private waitingFor: number[] = [];
  private debug = false;
  readonly state: GameState = {
    phase: "connecting", herder: null, trialIndex: 0, nTrials: 0, tick: 0, resumed: false, own: null, yaw: 0,
    targets: [], others: [], frameMs: [], lastOutcome: null, predictionErrorM: 0, markersShown: 0, partners: [],
    net: { corrections: [], partnerFrozen: [], frameAt: [], queue: null, minLead: null, margin: 4, starvedSeen: 0, reconnects: 0, delayTicks: 2, bufferTicks: 0, bufferAt: [], firstInputTick: null },
  };
  onFinished: (reason: string | null) => void = () => {};
  /** The seat is gone for good (refused, or taken over by another connection). */
  onGone: () => void = () => {};
  private abort = new AbortController();
  private stopped = false;

  private timeLimit = 0;
  private noticeTimer = 0;
  /** This trial's block marks the cows out of view. */
  private cowMarkers = false;
  private frameTimes: number[] = [];
  /** The trial's attention measures, sent after its end. */
  private attention = new AttentionTracker();
  private attentionSent = -1;

  constructor(private root: HTMLElement, wsUrl: string, token: string, private hud: HudOptions = {}) {
    this.conn = new Connection(wsUrl, token);
    this.conn.onMessage = (m) => this.onMessage(m);
    this.conn.onStatus = (s, d) => {
      // Said plainly, and never overwritten by "connection lost" once the seat is elsewhere.
      if (s === "refused") {
        this.showOverlay(`${esc(this.t("error_title"))}: ${esc(d ?? "")}`, "refused");
        this.onGone();
      } else if (s === "retrying") this.showOverlay(esc(this.t("seat_elsewhere")), "elsewhere");
      else if (s === "closed" && d === "replaced") {
        this.showOverlay(esc(this.t("replaced")), "replaced");
        this.onGone();
      }
      else if (s === "closed" && this.state.phase !== "finished" && this.overlayKind !== "elsewhere") this.showOverlay(esc(this.t("connection_lost")), "lost");
    };
    (window as unknown as { __corral: GameState }).__corral = this.state;
  }

  start(): void {
    this.root.innerHTML = `
      <div class="game">
        <canvas class="view"></canvas>
        <div class="centre-mark" aria-hidden="true"></div>
        <div class="cow-markers" aria-hidden="true"></div>
        <div class="hud">
          <div class="hud-trial"></div>
          <div class="hud-time"></div>
          <div class="hud-cows"></div>
          <div class="hud-partner"></div>
          <div class="hud-hint"></div>
        </div>
        <div class="countdown" aria-live="polite"></div>
        <div class="room-notice hidden" role="status"><strong></strong> <span></span></div>
        <div class="overlay hidden"></div>
        <pre class="debug hidden"></pre>
      </div>`;
    const signal = this.abort.signal;
    window.addEventListener("keydown", (e) => this.onKey(e, true), { signal });
    window.addEventListener("keyup", (e) => this.onKey(e, false), { signal });
    window.addEventListener("blur", () => {
      this.keys = 0;
      this.attention.focus(false, performance.now());
    }, { signal });
    window.addEventListener("focus", () => this.attention.focus(true, performance.now()), { signal });
    document.addEventListener("visibilitychange", () => {
      this.attention.visibility(document.hidden, performance.now());
      this.conn.sendVisibility(document.hidden);
    }, { signal });
    const canvas = this.root.querySelector("canvas")!;
    canvas.addEventListener("click", () => canvas.requestPointerLock?.(), { signal });
    document.addEventListener("pointerlockchange", () => {
      if (document.pointerLockElement !== canvas && this.state.phase === "running") this.attention.pointerLockLost();
    }, { signal });
    document.addEventListener("mousemove", (e) => {
      this.attention.input(performance.now());
      if (document.pointerLockElement !== canvas) return;
      this.yaw += e.movementX * MOUSE_RAD_PER_PX;
      this.pitch = Math.max(-1.2, Math.min(1.2, this.pitch - e.movementY * MOUSE_RAD_PER_PX));
    }, { signal });
    window.addEventListener("resize", () => this.view?.resize(window.innerWidth, window.innerHeight), { signal });
    this.conn.connect();
    requestAnimationFrame((t) => this.frame(t));
  }

  private onKey(e: KeyboardEvent, down: boolean): void {
    if (down) learnKey(e);
    this.attention.input(performance.now());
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
        const tickMs = m.field.dt * 1000;
        this.clock ??= new TickClock(tickMs);
        this.inputClock = new InputClock(tickMs);
        // The room takes a new connection's page as visible: say so when it is not.
        if (document.hidden) this.conn.sendVisibility(true);
        this.hideOverlay();
        break;
      }
      case "trial_start": {
        this.slots = m.herders;
        this.nTargets = m.n_targets;
        this.timeLimit = m.time_limit_s;
        this.cowMarkers = m.cow_markers === true;
        if (this.view) this.view.readableCows = m.readable_cows !== false;
        this.state.trialIndex = m.trial_index;
        this.state.nTrials = m.n_trials;
        // A new world: its snapshots and its tick count start over. The interpolation delay
        // keeps what it learnt of the link's jitter (the link is the same), and the
        // countdown's snapshots teach the clock (timelineTick) before the first running tick.
        this.buffer.clear();
        this.clock?.reset();
        this.predictor?.reset();
        this.inputClock?.reset();
        this.countdownInputs = false;
        this.state.net.firstInputTick = null;
        this.view?.setCounts(m.n_targets, m.herders.length);
        this.renderHud();
        break;
      }
      case "snapshot": {
        // The trial's first running frame on this page: its attention is measured from here.
        if (m.phase === "running" && this.attention.watching !== m.trial_index && this.attentionSent !== m.trial_index) {
          this.attention.begin(m.trial_index, performance.now(), document.hidden, document.hasFocus());
        }
        this.state.tick = m.tick;
        if (m.phase === "running" && this.state.phase !== "running") this.enterRunning();
        this.state.phase = m.phase;
        this.phaseLeft = m.phase_left_s;
        this.phaseLeftAt = performance.now();
        this.state.targets = m.targets;
        if (this.view && this.nTargets !== m.targets.length) {
          this.nTargets = m.targets.length;
          this.view.setCounts(m.targets.length, m.herders.length);
        }
        const values: number[] = [];
        for (const t of m.targets) values.push(t.x, t.y, t.vx, t.vy);
        for (const h of m.herders) values.push(h.x, h.y, h.vx, h.vy);
        this.headings = m.herders.map((h) => h.heading);
        const at = this.field ? timelineTick(m.phase, m.tick, m.phase_left_s, this.field.dt) : null;
        this.buffer.push({ tick: at ?? m.tick, values });
        if (this.clock && at !== null) this.delay.observe(this.clock.observe(at, performance.now()), performance.now());
        const me = this.state.herder;
        if (me !== null && this.predictor) {
          const h = m.herders[me];
          if (this.predictor.position() === null) this.yaw = h.heading;
          const ahead = this.predictor.reconcile({ x: h.x, y: h.y }, m.acks[me], m.leads_us[me]);
          if (ahead > 0) {
            // The room repeated our last input for ticks we had not sent yet: skip them.
            this.conn.skipTo(m.acks[me]);
            this.inputClock?.skip(ahead);
          }
          this.state.predictionErrorM = this.predictor.lastError;
          this.frameCorrection = Math.max(this.frameCorrection, this.predictor.lastError);
          // The room repeated our last input at this tick (its queue for us ran dry; the
          // repeat stands in for the late input, so the ack moves on all the same).
          if (m.phase === "running" && m.acks[me] > 0 && m.leads_us[me] === NO_LEAD && m.tick === this.prevTick + 1) this.state.net.starvedSeen++;
          this.prevTick = m.tick;
          if (m.phase === "running" && this.inputClock) {
            this.inputClock.observeLead(m.acks[me], m.leads_us[me], performance.now());
            this.state.net.queue = m.queued[me];
            if (this.state.net.firstInputTick === null && m.acks[me] > 0 && m.leads_us[me] !== NO_LEAD) this.state.net.firstInputTick = m.tick;
            this.state.net.minLead = this.inputClock.minLead();
            this.state.net.margin = this.inputClock.margin;
          }
        }
        this.renderHud();
        break;
      }
      case "phase_changed": {
        if (m.phase === "running" && this.state.phase !== "running") this.enterRunning();
        this.state.phase = m.phase;
        this.reason = m.reason;
        this.waitingFor = m.waiting_for;
        this.phaseLeft = m.seconds_left;
        this.phaseLeftAt = performance.now();
        if (m.phase === "finished") this.onFinished(m.reason);
        this.renderHud();
        break;
      }
      case "trial_end": {
        this.state.lastOutcome = m.outcome;
        const report = this.attention.end(m.trial_index, performance.now(), layoutName());
        if (report) {
          this.conn.sendAttention(m.trial_index, report);
          this.attentionSent = m.trial_index;
        }
        break;
      }
      case "notice": {
        // The researchers' message: over the game for 12 s (plain text).
        const n = this.root.querySelector<HTMLElement>(".room-notice")!;
        n.querySelector("strong")!.textContent = this.t("notice_title");
        n.querySelector("span")!.textContent = m.text;
        n.classList.remove("hidden");
        clearTimeout(this.noticeTimer);
        this.noticeTimer = window.setTimeout(() => n.classList.add("hidden"), 12000);
        break;
      }
      case "error":
        if (!m.fatal) console.warn("server:", m.message);
        break;
    }
  }

  /** The input loop runs inside the frame loop: one input per elapsed input tick
   * (the room queues a burst and applies one per tick, so the prediction stays exact). */
  private localTicks(now: number): void {
    if (!this.inputsFlow(now)) return;
    const n = this.inputClock?.due(now) ?? 0;
    for (let i = 0; i < n; i++) {
      if (this.state.herder === null || !this.predictor) continue;
      const seq = this.conn.sendInput(this.keys, this.yaw);
      this.inputClock?.sent(seq);
      this.predictor.applyLocal({ seq, keys: this.keys, yaw: this.yaw });
    }
  }

  /** Whether inputs go to the room at local time `now`: while the trial runs, and from a
   * round trip (and a tick) before its countdown ends, so that the first input is queued
   * in the room by the trial's first step. The room does not step a countdown, so the
   * inputs wait there and the first step applies the first of them: the herder walks from
   * the first tick (the partner sees it and the cows feel it), not a round trip later.
   * The prediction shows them at once, as it always does (the own herder is drawn where
   * the inputs sent so far take it). */
  private inputsFlow(now: number): boolean {
    if (this.state.phase === "running") return true;
    if (this.state.phase !== "countdown" || !this.field) return false;
    if (this.countdownInputs) return true;
    // The newest snapshot's `phase_left_s`, less the time since it came, is what was left
    // half a round trip ago; an input sent now reaches the room half a round trip on: so
    // start a round trip (and a tick) before the end. The link's smallest round trip, at
    // most 10 ticks (past the queue's bound a burst would be skipped), those 10 while none
    // is measured yet: a start too late only stands the herder still for the difference,
    // one too early queues a few inputs more, which the leads then take back. (Not the
    // tick clock: after a pause in the countdown its offset is stale by the pause.)
    if (this.phaseLeft === null) return false;
    const dtMs = this.field.dt * 1000, rtt = this.conn.minRttMs ?? Infinity;
    const leftMs = this.phaseLeft * 1000 - (now - this.phaseLeftAt);
    this.countdownInputs = leftMs <= (Math.min(rtt / dtMs, COUNTDOWN_INPUT_TICKS_MAX) + 1) * dtMs;
    return this.countdownInputs;
  }
  /** Inputs of this trial were sent from its countdown (`inputsFlow`). */
  private countdownInputs = false;
  /** When the newest snapshot (and its `phase_left_s`) came, local ms. */
  private phaseLeftAt = 0;

  /** Into a running trial (its start, or a resume): the input clock starts again (one
   * input ahead, its phase then locked to the room's by the leads), as the bot's does —
   * unless it started in the countdown, whose inputs the room now applies. */
  private enterRunning(): void {
    if (!this.countdownInputs) this.inputClock?.reset();
    this.countdownInputs = false;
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
    this.attention.frame(now);
    this.localTicks(now);
    if (this.view && this.field) {
      const renderTick = this.clock?.now(now) ?? null;
      const delay = this.delay.advance((now - this.lastFrame) / (this.field.dt * 1000));
      this.lastFrame = now;
      // Every entity is [x, y, vx, vy]: across a gap, a few ticks along the velocity.
      const values = renderTick === null ? null
        : this.buffer.sampleAt(renderTick - delay, EXTRAPOLATION_TICKS, this.field.dt, (k) => (k % 4 < 2 ? k + 2 : -1));
      this.state.net.delayTicks = delay;
      this.state.net.bufferTicks = renderTick === null ? 0 : (this.buffer.newestTick() ?? 0) - (renderTick - delay);
      const nT = this.nTargets;
      if (values) {
        for (let i = 0; i < nT; i++) this.view.placeCow(i, values[4 * i], values[4 * i + 1], values[4 * i + 2], values[4 * i + 3]);
        const others: { x: number; y: number }[] = [];
        const speeds: number[] = [];
        const partners: GameState["partners"] = [];
        for (let h = 0; h < this.slots.length; h++) {
          const x = values[4 * nT + 4 * h], y = values[4 * nT + 4 * h + 1];
          this.view.placeHerder(h, x, y, this.headings[h] ?? 0, h !== this.state.herder);
          const away = this.waitingFor.includes(h);
          const aa = this.slots[h]?.kind === "artificial";
          const label = this.t(away ? "label_partner_away" : aa ? "label_partner_aa" : "label_partner");
          this.view.markHerder(h, label, away);
          if (h !== this.state.herder) partners.push({ herder: h, label, away });
          if (h !== this.state.herder) {
            others.push({ x, y });
            speeds.push(Math.hypot(values[4 * nT + 4 * h + 2], values[4 * nT + 4 * h + 3]));
          }
        }
        this.state.others = others;
        this.drawnOtherSpeed = speeds;
        this.state.partners = partners;
      }
      // Own herder: the prediction, advanced by the part of a tick already elapsed with
      // the keys held now, so a key press shows in the very next frame.
      const p = this.predictor?.position();
      if (p) {
        const frac = this.state.phase === "running" || this.countdownInputs ? (this.inputClock?.fraction(now) ?? 0) : 0;
        const v = velocity(this.keys, this.yaw, this.field.human_speed);
        const x = p.x + v.x * this.field.dt * frac, y = p.y + v.y * this.field.dt * frac;
        this.state.own = { x, y };
        this.view.setEye(x, y, this.yaw, this.pitch);
      }
      this.state.yaw = this.yaw;
      this.view.render();
      this.drawMarkers();
      this.traceFrame(now);
    }
    const ft = performance.now() - started;
    this.state.frameMs.push(ft);
    if (this.state.frameMs.length > 600) this.state.frameMs.shift();
    // Frame times (rAF), for the overlay's frame rate and interval p95: what is drawn,
    // not only the JavaScript's share of a frame.
    this.frameTimes.push(now);
    while (this.frameTimes.length > 2 && this.frameTimes[0] < now - 2000) this.frameTimes.shift();
    if (this.debug) this.renderDebug(ft);
    requestAnimationFrame((t) => this.frame(t));
  }

  /** The block's `cow_markers`: an arrow at the screen's edge for each cow out of view and
   * not yet in the zone (at the position drawn this frame). */
  private drawMarkers(): void {
    const box = this.root.querySelector<HTMLElement>(".cow-markers");
    if (!box || !this.view) return;
    const show = this.cowMarkers && (this.state.phase === "running" || this.state.phase === "countdown");
    const cows = show ? this.view.cowPositions() : [];
    while (box.children.length < cows.length) box.appendChild(document.createElement("span"));
    let shown = 0;
    cows.forEach((c, i) => {
      const el = box.children[i] as HTMLElement;
      const m = this.state.targets[i]?.contained ? null : edgeMarker(this.view!.seen(c.x, c.y, 0.8));
      el.hidden = m === null;
      if (m) {
        shown++;
        el.style.left = `${(m.left * 100).toFixed(2)}%`;
        el.style.top = `${(m.top * 100).toFixed(2)}%`;
        el.style.transform = `translate(-50%, -50%) rotate(${m.angle.toFixed(3)}rad)`;
      }
    });
    for (let i = cows.length; i < box.children.length; i++) (box.children[i] as HTMLElement).hidden = true;
    this.state.markersShown = shown;
  }

  /** Records this frame's own correction and whether the partner was drawn frozen. */
  private traceFrame(now: number): void {
    const t = this.state.net;
    const cap = 6000;
    const moving = this.state.phase === "running";
    let frozen = false;
    if (moving && this.state.others.length && this.lastPartner.length === this.state.others.length) {
      frozen = this.state.others.some((o, i) => o.x === this.lastPartner[i].x && o.y === this.lastPartner[i].y && this.partnerMoving(i));
    }
    this.lastPartner = this.state.others.map((o) => ({ ...o }));
    if (moving) {
      t.corrections.push(this.frameCorrection);
      t.partnerFrozen.push(frozen);
      t.frameAt.push(now);
      t.bufferAt.push(t.bufferTicks);
      if (t.corrections.length > cap) { t.corrections.shift(); t.partnerFrozen.shift(); t.frameAt.shift(); t.bufferAt.shift(); }
    }
    t.reconnects = this.conn.stats().reconnects;
    this.frameCorrection = 0;
  }

  /** Whether other herder `i` (in `state.others` order) was moving at the moment drawn
   * (its speed there, interpolated, or the newest snapshot's when the buffer ran dry): a
   * drawn position that stands still then is a freeze; one that stands because the
   * partner stood (before its first step, say) is not. */
  private partnerMoving(i: number): boolean {
    const v = this.drawnOtherSpeed[i];
    return v !== undefined && v > 0.01;
  }
  private drawnOtherSpeed: number[] = [];
  /** Each herder's heading in the newest snapshot (drawn as is: a few ticks ahead of the
   * interpolated position, which nobody can see). */
  private headings: number[] = [];

  /** Frames drawn per second over the last 2 s, and the 95th percentile of the interval
   * between them. */
  private frameRateLine(): string {
    const t = this.frameTimes;
    if (t.length < 3) return "frames     –";
    const gaps = t.slice(1).map((x, i) => x - t[i]).sort((a, b) => a - b);
    const fps = (gaps.length * 1000) / (t[t.length - 1] - t[0]);
    const p95 = gaps[Math.min(gaps.length - 1, Math.floor(gaps.length * 0.95))];
    return `frames     ${fps.toFixed(1)} fps, interval p95 ${p95.toFixed(1)} ms`;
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
      `interp.    ${this.state.net.delayTicks.toFixed(1)} ticks behind, ${this.state.net.bufferTicks.toFixed(1)} buffered\n` +
      `inputs     ${this.state.net.minLead === null ? "–" : this.state.net.minLead.toFixed(1) + " ms"} early at least (aim ${this.state.net.margin.toFixed(0)} ms), ${this.state.net.queue ?? "–"} queued\n` +
      `corrected  ${this.state.net.corrections.filter((c) => c > 0.01).length} of ${this.state.net.corrections.length} frames > 1 cm\n` +
      `starved    ${this.state.net.starvedSeen} ticks (our last input repeated)\n` +
      `reconnects ${this.state.net.reconnects}\n` +
      `${this.frameRateLine()}\n` +
      `JS work    ${ft.toFixed(2)} ms a frame (mean ${mean.toFixed(2)})\n` +
      `tick       ${this.state.tick}`;
  }

  /** A HUD word in the study's language. */
  private t(k: string, vars: Record<string, string | number> = {}): string {
    const w = this.hud.strings?.[k] ?? HUD_WORDS[k] ?? k;
    return w.replace(/\{(\w+)\}/g, (m, v) => (v in vars ? String(vars[v]) : m));
  }

  /** The HUD: trial k of n, time left, cows in the zone, the partner; the countdown
   * above the view's centre line (it hides no cow), the pause and break overlays. */
  private renderHud(): void {
    const q = (s: string) => this.root.querySelector(s) as HTMLElement;
    // Written only when it changes: the HUD is redrawn 50 times a second.
    const set = (sel: string, text: string) => {
      if (this.hudText.get(sel) === text) return;
      this.hudText.set(sel, text);
      q(sel).textContent = text;
    };
    const n = this.state.nTrials;
    set(".hud-trial", n ? this.t("hud_trial", { k: Math.min(this.state.trialIndex + 1, n), n }) : "");
    const dt = this.field?.dt ?? 0; // no welcome yet: no tick has run
    const running = this.state.phase === "running" || this.state.phase === "paused";
    const left = running ? this.timeLimit - this.state.tick * dt : this.timeLimit;
    set(".hud-time", this.timeLimit > 0 ? this.t("hud_time", { time: clock(left) }) : "");
    if (this.hudText.get("low") !== String(running && left <= 10)) {
      this.hudText.set("low", String(running && left <= 10));
      q(".hud-time").classList.toggle("low", running && left <= 10);
    }
    const inZone = this.state.targets.filter((t) => t.contained).length;
    set(".hud-cows", this.nTargets ? this.t("hud_cows", { k: inZone, n: this.nTargets }) : "");
    const me = this.state.herder;
    const partner = this.slots.find((_, i) => i !== me);
    let ptext = this.t("hud_alone");
    if (partner) {
      const i = this.slots.indexOf(partner);
      ptext = partner.kind === "artificial" ? this.t("hud_partner_aa") : this.waitingFor.includes(i) ? this.t("hud_partner_away") : this.t("hud_partner_human");
    }
    set(".hud-partner", ptext);
    set(".hud-hint", `${this.t("hud_hint", { keys: keysText() })} · F2`);
    const secs = Math.ceil(this.phaseLeft ?? 0);
    set(".countdown", this.state.phase === "countdown" ? this.t("hud_starting", { s: secs }) : "");
    const e = esc;
    switch (this.state.phase) {
      case "paused":
        this.showOverlay(`${e(this.reason === "seat_disconnected" ? this.t("hud_paused_partner") : this.reason === "tab_hidden" ? this.t("hud_paused_hidden") : this.t("hud_paused"))}<br>${e(this.t("hud_paused_wait", { s: secs }))}`, "paused");
        break;
      case "inter_trial":
        if (this.reason === "partner_replaced") this.showOverlay(`${e(this.t("hud_partner_replaced"))}<br>${e(this.t("hud_next", { s: secs }))}`, "partner_replaced");
        else if (this.reason === "break") this.showOverlay(`<div class="break-text">${this.hud.breakHtml ?? ""}</div>${e(this.t("hud_break", { s: secs }))}`, "break");
        else this.showOverlay(`${e(this.t("hud_trial_done"))}${this.state.lastOutcome === "timeout" ? " " + e(this.t("hud_time_up")) : ""}<br>${e(this.t("hud_next", { s: secs }))}`, "inter_trial");
        break;
      case "lobby":
        this.showOverlay(e(this.t("hud_waiting_partner")), "lobby");
        break;
      case "finished":
        this.showOverlay(e(this.reason === "all_trials_done" ? this.t("hud_all_done") : this.t("hud_ended")), "finished");
        break;
      default:
        this.hideOverlay();
    }
  }

  private overlayKind: string | null = null;
  private overlayHtml: string | null = null;
  private hudText = new Map<string, string>();

  private showOverlay(html: string, kind = "message"): void {
    const o = this.root.querySelector(".overlay") as HTMLElement | null;
    if (!o) return;
    if (this.overlayKind === kind && this.overlayHtml === html && !o.classList.contains("hidden")) return;
    this.overlayKind = kind;
    this.overlayHtml = html;
    o.dataset.kind = kind;
    o.innerHTML = html;
    o.classList.remove("hidden");
  }

  private hideOverlay(): void {
    if (this.overlayKind === null) return;
    this.overlayKind = null;
    this.overlayHtml = null;
    this.root.querySelector(".overlay")?.classList.add("hidden");
  }
}
