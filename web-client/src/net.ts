// The WebSocket connection: hello, typed messages, inputs with sequence numbers, pongs,
// automatic reconnection with the same token (the server resumes the seat).

import { PROTOCOL_VERSION, type ClientMsg, type ServerMsg } from "./protocol";

export interface NetStats { rttMs: number | null; snapshotsPerS: number; }

export class Connection {
  private ws: WebSocket | null = null;
  private seq = 0;
  private closedByUs = false;
  private snapshotTimes: number[] = [];
  rttMs: number | null = null;
  onMessage: (m: ServerMsg) => void = () => {};
  onStatus: (s: "connecting" | "open" | "closed" | "refused", detail?: string) => void = () => {};

  constructor(private url: string, private token: string) {}

  connect(): void {
    this.onStatus("connecting");
    const ws = new WebSocket(this.url);
    this.ws = ws;
    ws.onopen = () => {
      this.send({ type: "hello", version: PROTOCOL_VERSION, token: this.token });
      this.onStatus("open");
    };
    ws.onmessage = (ev) => {
      const m = JSON.parse(ev.data as string) as ServerMsg;
      if (m.type === "ping") {
        this.rttMs = m.last_rtt_ms;
        this.send({ type: "pong", server_time_ms: m.server_time_ms, client_time_ms: Date.now() });
        return;
      }
      if (m.type === "snapshot") {
        const now = performance.now();
        this.snapshotTimes.push(now);
        while (this.snapshotTimes.length && this.snapshotTimes[0] < now - 1000) this.snapshotTimes.shift();
      }
      if (m.type === "error" && m.fatal) {
        this.closedByUs = true;
        this.onStatus("refused", m.message);
      }
      this.onMessage(m);
    };
    ws.onclose = (ev) => {
      this.onStatus("closed");
      // 1000: the room finished (nothing to come back to); anything else: reconnect.
      if (!this.closedByUs && ev.code !== 1000) setTimeout(() => this.connect(), 1000);
    };
  }

  /** Sends an input; returns its sequence number. */
  sendInput(keys: number, yaw: number): number {
    this.seq += 1;
    this.send({ type: "input", seq: this.seq, keys, yaw });
    return this.seq;
  }

  /** After a reconnect the server's ack for us restarts from what it had; keep counting up. */
  nextSeq(): number {
    return this.seq + 1;
  }

  private send(m: ClientMsg): void {
    if (this.ws && this.ws.readyState === WebSocket.OPEN) this.ws.send(JSON.stringify(m));
  }

  stats(): NetStats {
    return { rttMs: this.rttMs, snapshotsPerS: this.snapshotTimes.length };
  }

  close(): void {
    this.closedByUs = true;
    this.ws?.close();
  }
}
