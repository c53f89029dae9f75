// The WebSocket connection: hello, typed messages, inputs with sequence numbers, pongs,
// and reconnection with the same token (the server resumes the seat) that keeps trying,
// with backoff, until the server says the seat is gone for good.
//
// - The seat's input sequence continues across reconnects and reloads: the first input
//   of a connection carries the welcome's `next_seq` (the room drops anything older).
// - A connection the server has sent nothing on for `silenceMs` (it sends a snapshot
//   every tick and a ping every second) is dead: it is closed and a new one opened.
// - Gone for good: a close 1000 (the room finished), 4001 (a newer connection took the
//   seat), or a fatal error without `retry` (unknown token, finished room, version).

import { PROTOCOL_VERSION, decodeServerFrame, type AttentionReport, type ClientMsg, type ServerMsg } from "./protocol";

export interface NetStats { rttMs: number | null; snapshotsPerS: number; reconnects: number; }

/** Close codes the server uses (see ws.rs). */
export const CLOSE_ROOM_FINISHED = 1000, CLOSE_REPLACED = 4001;

/** Backoff before reconnect attempt `n` (0-based), ms: 250, 500, 1000, ... up to 5 s. */
export function backoffMs(n: number): number {
  return Math.min(5000, 250 * 2 ** Math.min(n, 5));
}

export class Connection {
  private ws: WebSocket | null = null;
  private seq = 0;
  private closedByUs = false;
  private gone = false;
  private attempts = 0;
  private lastHeard = 0;
  private watchdog: ReturnType<typeof setInterval> | null = null;
  private snapshotTimes: number[] = [];
  rttMs: number | null = null;
  /** The smallest round trip measured on this connection, ms: what the link takes (a
   * sample taken while the page was busy, loading say, is only ever larger). */
  minRttMs: number | null = null;
  reconnects = 0;
  onMessage: (m: ServerMsg) => void = () => {};
  onStatus: (s: "connecting" | "open" | "closed" | "refused" | "retrying", detail?: string) => void = () => {};

  constructor(private url: string, private token: string, private silenceMs = 4000) {}

  connect(): void {
    if (this.gone || this.closedByUs) return;
    this.onStatus("connecting");
    const ws = new WebSocket(this.url);
    this.minRttMs = null;
    // Snapshots come as binary frames (50 a second), everything else as JSON text.
    ws.binaryType = "arraybuffer";
    this.ws = ws;
    this.lastHeard = performance.now();
    let refused: { retry: boolean; message: string } | null = null;
    ws.onopen = () => {
      if (this.ws !== ws) return;
      this.send({ type: "hello", version: PROTOCOL_VERSION, token: this.token });
      this.onStatus("open");
    };
    ws.onmessage = (ev) => {
      if (this.ws !== ws) return;
      this.lastHeard = performance.now();
      const m = decodeServerFrame(ev.data as string | ArrayBuffer);
      if (m.type === "ping") {
        this.rttMs = m.last_rtt_ms;
        if (m.last_rtt_ms !== null) this.minRttMs = Math.min(this.minRttMs ?? Infinity, m.last_rtt_ms);
        this.send({ type: "pong", server_time_ms: m.server_time_ms, client_time_ms: Date.now() });
        return;
      }
      if (m.type === "welcome") {
        this.attempts = 0;
        // The room's sequence for this seat continues: never send below it.
        this.seq = Math.max(0, m.next_seq - 1);
      }
      if (m.type === "snapshot") {
        const now = performance.now();
        this.snapshotTimes.push(now);
        while (this.snapshotTimes.length && this.snapshotTimes[0] < now - 1000) this.snapshotTimes.shift();
      }
      if (m.type === "error" && m.fatal) refused = { retry: m.retry, message: m.message };
      this.onMessage(m);
    };
    ws.onclose = (ev) => {
      if (this.ws !== ws) return;
      this.ws = null;
      if (this.closedByUs) return;
      const forGood = ev.code === CLOSE_ROOM_FINISHED || ev.code === CLOSE_REPLACED || (refused !== null && !refused.retry);
      if (forGood) {
        this.gone = true;
        this.stopWatchdog();
        if (refused) this.onStatus("refused", refused.message);
        else this.onStatus("closed", ev.code === CLOSE_REPLACED ? "replaced" : "finished");
        return;
      }
      this.onStatus(refused ? "retrying" : "closed", refused?.message);
      const wait = backoffMs(this.attempts++);
      this.reconnects++;
      setTimeout(() => this.connect(), wait);
    };
    this.startWatchdog();
  }

  private startWatchdog(): void {
    if (this.watchdog !== null) return;
    let lastCheck = performance.now();
    this.watchdog = setInterval(() => {
      const now = performance.now();
      // The page itself was frozen (a hitch, a debugger, a suspended tab): what arrived
      // meanwhile has not been handled yet, so do not blame the network for it.
      if (now - lastCheck > 2000) this.lastHeard = now;
      lastCheck = now;
      const ws = this.ws;
      if (!ws || ws.readyState !== WebSocket.OPEN) return;
      if (now - this.lastHeard > this.silenceMs) {
        // Dead (a network that went away without a FIN): drop it and start over. The
        // browser may take long to fire `close` on a dead socket, so do not wait for it.
        ws.onclose = null;
        ws.onmessage = null;
        try { ws.close(); } catch { /* already closing */ }
        this.ws = null;
        this.onStatus("closed", "silent");
        this.reconnects++;
        setTimeout(() => this.connect(), backoffMs(this.attempts++));
      }
    }, 500);
  }

  private stopWatchdog(): void {
    if (this.watchdog !== null) clearInterval(this.watchdog);
    this.watchdog = null;
  }

  /** Sends an input; returns its sequence number. */
  sendInput(keys: number, yaw: number): number {
    this.seq += 1;
    this.send({ type: "input", seq: this.seq, keys, yaw });
    return this.seq;
  }

  /** The page was hidden or shown. */
  sendVisibility(hidden: boolean): void {
    this.send({ type: "visibility", hidden });
  }

  /** What the page measured of the participant's attention during a trial. */
  sendAttention(trialIndex: number, report: AttentionReport): void {
    this.send({ type: "attention", trial_index: trialIndex, report });
  }

  /** Inputs up to `seq` are not to be sent (the room played their ticks already). */
  skipTo(seq: number): void {
    this.seq = Math.max(this.seq, seq);
  }

  /** The sequence number the next input will carry. */
  nextSeq(): number {
    return this.seq + 1;
  }

  private send(m: ClientMsg): void {
    if (this.ws && this.ws.readyState === WebSocket.OPEN) this.ws.send(JSON.stringify(m));
  }

  stats(): NetStats {
    return { rttMs: this.rttMs, snapshotsPerS: this.snapshotTimes.length, reconnects: this.reconnects };
  }

  close(): void {
    this.closedByUs = true;
    this.stopWatchdog();
    this.ws?.close();
  }
}
