import { describe, expect, it } from "vitest";
import { decodeServerFrame, decodeSnapshot, SNAPSHOT_FRAME } from "./protocol";
import golden from "./protocol/snapshot.golden.json";

// The golden frames are written by the Rust encoder (`corral-protocol`'s tests): the
// generated decoder must give back exactly the message that was encoded.
const bytes = (hex: string): ArrayBuffer => {
  const b = new Uint8Array(hex.length / 2);
  for (let i = 0; i < b.length; i++) b[i] = parseInt(hex.slice(2 * i, 2 * i + 2), 16);
  return b.buffer;
};

describe("binary snapshots", () => {
  it("decode to the message the server encoded, number for number", () => {
    expect(golden.length).toBeGreaterThan(1);
    for (const g of golden) {
      expect(decodeSnapshot(bytes(g.hex))).toEqual(g.msg);
      expect(decodeServerFrame(bytes(g.hex))).toEqual(g.msg);
    }
  });

  it("text frames are JSON", () => {
    expect(decodeServerFrame('{"type":"ping","server_time_ms":5,"last_rtt_ms":null}')).toEqual({
      type: "ping",
      server_time_ms: 5,
      last_rtt_ms: null,
    });
  });

  it("refuse a frame that is cut short, too long or of another kind", () => {
    const good = new Uint8Array(bytes(golden[0].hex));
    expect(good[0]).toBe(SNAPSHOT_FRAME);
    expect(() => decodeSnapshot(good.slice(0, good.length - 1).buffer)).toThrow();
    expect(() => decodeSnapshot(new Uint8Array([...good, 0]).buffer)).toThrow();
    const other = good.slice();
    other[0] = 2;
    expect(() => decodeSnapshot(other.buffer)).toThrow();
    const phase = good.slice();
    phase[1] = 99;
    expect(() => decodeSnapshot(phase.buffer)).toThrow();
  });
});
