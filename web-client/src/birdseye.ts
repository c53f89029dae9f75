// The bird's-eye view of the field, for the admin's live monitor and replay. The field
// (its size, the CZ) is the server's: a room's `welcome`, a replay's `field`.

import type { FieldInfo } from "./protocol";

export interface Frame {
  herders: { x: number; y: number; heading: number }[];
  targets: { x: number; y: number; contained: boolean }[];
}

/** What the view needs of the field. */
export type Field = Pick<FieldInfo, "half_width" | "half_depth" | "cz_radius">;

export const HERDER_COLOURS = ["#1f77b4", "#ff7f0e", "#9467bd", "#8c564b"];

export function drawBirdseye(cv: HTMLCanvasElement, field: Field, frame: Frame | null, trails: [number, number][][] = []): void {
  const ctx = cv.getContext("2d")!;
  const sx = (x: number) => ((x + field.half_width) / (2 * field.half_width)) * cv.width;
  const sy = (y: number) => ((field.half_depth - y) / (2 * field.half_depth)) * cv.height;
  const k = cv.width / (2 * field.half_width);
  ctx.fillStyle = "#e6f0dc";
  ctx.fillRect(0, 0, cv.width, cv.height);
  ctx.strokeStyle = "#888";
  ctx.lineWidth = 2;
  ctx.strokeRect(1, 1, cv.width - 2, cv.height - 2);
  ctx.fillStyle = "rgba(220,40,40,0.35)";
  ctx.beginPath();
  ctx.arc(sx(0), sy(0), field.cz_radius * k, 0, 2 * Math.PI);
  ctx.fill();
  trails.forEach((pts, i) => {
    if (pts.length < 2) return;
    ctx.strokeStyle = HERDER_COLOURS[i % HERDER_COLOURS.length];
    ctx.globalAlpha = 0.6;
    ctx.beginPath();
    pts.forEach(([x, y], j) => (j ? ctx.lineTo(sx(x), sy(y)) : ctx.moveTo(sx(x), sy(y))));
    ctx.stroke();
    ctx.globalAlpha = 1;
  });
  if (!frame) return;
  for (const t of frame.targets) {
    ctx.fillStyle = t.contained ? "#2ca02c" : "#222";
    ctx.beginPath();
    ctx.arc(sx(t.x), sy(t.y), Math.max(3, 0.8 * k), 0, 2 * Math.PI);
    ctx.fill();
  }
  frame.herders.forEach((h, i) => {
    const c = HERDER_COLOURS[i % HERDER_COLOURS.length];
    ctx.fillStyle = c;
    ctx.strokeStyle = c;
    ctx.beginPath();
    ctx.arc(sx(h.x), sy(h.y), Math.max(4, 1.0 * k), 0, 2 * Math.PI);
    ctx.fill();
    ctx.beginPath();
    ctx.moveTo(sx(h.x), sy(h.y));
    ctx.lineTo(sx(h.x + 3 * Math.sin(h.heading)), sy(h.y + 3 * Math.cos(h.heading)));
    ctx.stroke();
  });
}
