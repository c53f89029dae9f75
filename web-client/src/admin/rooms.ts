// The live rooms screen: every room's health and what it is (study, block, conditions, who
// holds each seat; phase, trial, tick lateness, seats with RTT, input lead and starved
// ticks, each AA's decision times), buttons to message or end a room, and a live
// bird's-eye view of one with its legend, watched as a spectator over the WebSocket.

import { HERDER_COLOURS, drawBirdseye, type Frame } from "../birdseye";
import { esc } from "../html";
import { PROTOCOL_VERSION, decodeServerFrame, type AdminRoom, type ClientMsg, type DecisionHealth, type FieldInfo } from "../protocol";

/** An artificial seat: "AA" and its decision p50 / p99 (µs) once it has decided; for
 * `plan` also its plans (ms) and, marked, the plans that missed their deadline. */
export function aaSeat(d: DecisionHealth | undefined): string {
  if (!d || d.decisions === 0) return "AA";
  const us = (v: number) => (v < 100 ? v.toFixed(1) : v.toFixed(0));
  const p = d.plan;
  const plan = p && p.plans > 0
    ? `, plans ${p.p50_ms.toFixed(1)} / ${p.p99_ms.toFixed(1)} ms${p.missed > 0 ? ` <strong class="error">${p.missed} late</strong>` : ""}`
    : "";
  return `AA <span title="decision p50 / p99: ${d.decisions} timed of ${d.calls} calls">${us(d.p50_us)} / ${us(d.p99_us)} µs</span>${plan}`;
}

/** A human seat: connected, its round trip, how early its inputs reach the room (the lead of
 * the input applied at the latest tick) and the ticks that found its queue empty. */
function humanSeat(s: AdminRoom["seats"][number]): string {
  const rtt = s.rtt_ms === null ? "" : ` ${s.rtt_ms.toFixed(1)} ms`;
  const lead = s.input_lead_ms === null ? "" : ` <span title="input lead: how long before its tick the latest input arrived">lead ${s.input_lead_ms.toFixed(1)} ms</span>`;
  const starved = s.input_starved > 0 ? ` <span title="ticks that found the input queue empty">${s.input_starved} starved</span>` : "";
  return `${s.connected ? "●" : "○"}${rtt}${lead}${starved}`;
}

/** The rooms table, as HTML. */
export function roomsTable(rooms: AdminRoom[]): string {
  const ms = (v: number) => v.toFixed(2);
  return `<table class="rooms"><tr><th>room</th><th>what</th><th>phase</th><th>trial</th><th>tick lateness p50 / p99 / max (ms)</th><th>seats (who; RTT, input lead, starved ticks; AA decision p50 / p99)</th><th></th></tr>
      ${rooms.map((r) => `<tr data-room="${r.room_id}"><td>${r.room_id}</td><td>${roomWhat(r)}</td><td>${esc(r.phase)}${r.end_reason ? ` (${esc(r.end_reason)})` : ""}</td><td>${r.finished ? `${r.n_trials} / ${r.n_trials}` : `${Math.min(r.trial_index + 1, r.n_trials)} / ${r.n_trials}`}</td>
        <td>${ms(r.lateness.p50_ms)} / ${ms(r.lateness.p99_ms)} / ${ms(r.lateness.max_ms)}</td>
        <td>${r.seats.map((s, i) => `<div class="seat"><span class="who" style="color:${HERDER_COLOURS[i % HERDER_COLOURS.length]}">h${i} ${esc(r.seat_labels[i] ?? "")}</span> ${s.kind === "human" ? humanSeat(s) : aaSeat(s.decisions)}</div>`).join("")}</td>
        <td>${r.finished ? "" : `<button class="watch" data-token="${esc(r.spectator_token)}">watch</button> <button class="message secondary">message</button> <button class="end danger">end</button>`}</td></tr>`).join("")}</table>`;
}

/** A room's study, block and conditions (or what else it is for). */
function roomWhat(r: AdminRoom): string {
  const head = r.study ? `<strong>${esc(r.study)}</strong>${r.block ? ` · ${esc(r.block)}` : ""}` : esc(r.purpose);
  return `${head}<br><span class="small">${esc(r.kind)} · ${esc(r.conditions)}</span>`;
}

/** What the live map says above itself: the room, its trial and time left, the cows in the
 * zone, and who each colour is. */
export interface LiveStatus { room: number; phase: string; trial: number; nTrials: number; leftS: number | null; contained: number; cows: number; labels: string[] }

export function liveCaption(s: LiveStatus): string {
  const t = s.leftS === null ? 0 : Math.ceil(Math.max(0, s.leftS));
  const left = s.leftS === null ? "" : ` · ${Math.floor(t / 60)}:${String(t % 60).padStart(2, "0")} left`;
  const legend = s.labels.map((l, i) => `<span class="key"><i style="background:${HERDER_COLOURS[i % HERDER_COLOURS.length]}"></i>h${i} ${esc(l)}</span>`).join("");
  return `<div class="live-title">Room ${s.room} · ${esc(s.phase)} · trial ${s.trial + 1} of ${s.nTrials}${left} · cows in the zone ${s.contained} of ${s.cows}</div>
    <div class="legend">${legend}<span class="key"><i class="cow"></i>cow</span><span class="key"><i class="cow in"></i>cow in the zone</span><span class="key"><i class="zone"></i>zone</span><span class="key">lines: paths this trial</span></div>`;
}

/** The live view of one room on `canvas`; the field is the one the room's `welcome` names. */
export class LiveView {
  private ws: WebSocket | null = null;
  /** The room watched. */
  room: number | null = null;

  constructor(private canvas: HTMLCanvasElement, private caption: HTMLElement) {}

  watch(token: string, room: number, labels: string[] = []): void {
    this.ws?.close();
    this.room = room;
    this.canvas.classList.remove("hidden");
    this.caption.classList.remove("hidden");
    let timeLimit: number | null = null, trial = 0, nTrials = 0, dt = 0.02, shown = 0;
    const ws = new WebSocket((location.protocol === "https:" ? "wss://" : "ws://") + location.host + "/ws");
    ws.binaryType = "arraybuffer";
    this.ws = ws;
    let field: FieldInfo | null = null;
    let trails: [number, number][][] = [];
    const send = (m: ClientMsg) => ws.send(JSON.stringify(m));
    ws.onopen = () => send({ type: "hello", version: PROTOCOL_VERSION, token });
    ws.onclose = () => { if (this.ws === ws) this.stop(); };
    ws.onmessage = (ev) => {
      const m = decodeServerFrame(ev.data as string | ArrayBuffer);
      if (m.type === "welcome") {
        field = m.field;
        dt = m.field.dt;
        nTrials = m.n_trials;
      }
      if (m.type === "trial_start") {
        trails = [];
        timeLimit = m.time_limit_s;
        trial = m.trial_index;
        nTrials = m.n_trials;
      }
      if (m.type === "ping") send({ type: "pong", server_time_ms: m.server_time_ms, client_time_ms: Date.now() });
      if (m.type === "snapshot" && field) {
        if (m.phase === "running") m.herders.forEach((h, i) => (trails[i] = trails[i] ?? []).push([h.x, h.y]));
        const frame: Frame = { herders: m.herders, targets: m.targets };
        drawBirdseye(this.canvas, field, frame, trails);
        // The words five times a second (not at every snapshot).
        if (shown++ % 10 === 0) {
          const leftS = timeLimit !== null && m.phase === "running" ? timeLimit - m.tick * dt : null;
          this.caption.innerHTML = liveCaption({ room, phase: m.phase, trial, nTrials, leftS, contained: m.targets.filter((t) => t.contained).length, cows: m.targets.length, labels });
        }
      }
    };
  }

  stop(): void {
    this.ws?.close();
    this.ws = null;
    this.room = null;
    this.canvas.classList.add("hidden");
    this.caption.classList.add("hidden");
  }
}
