// The instructions' picture: the real scene (scene.ts, the game's own FieldView) drawn once
// from a participant's eyes — the field, the red zone, three cows and, when the session
// has paired trials, the partner — with labels placed where each is drawn.

import type { TrialsPlan } from "./protocol";
import { FieldView } from "./scene";
import { esc } from "./html";

export interface PictureWords { zone: string; cows: string; partner: string }

/** The eye, the cows (x, y, facing) and the partner of the picture, in field metres. */
export const PICTURE = {
  eye: { x: -16, y: -18 },
  cows: [
    { x: -9, y: -8, vx: 1, vy: 0.6 },
    { x: -4, y: -11, vx: -0.4, vy: 1 },
    { x: -11, y: -3, vx: 0.8, vy: -0.5 },
  ],
  partner: { x: -2, y: -20, heading: -0.6 },
};

/** Draws the picture into `img` (a still image: no WebGL context stays open) and its
 * labels into `labels` (positioned over it); false when this browser cannot draw WebGL
 * (the page then shows the text alone). */
export function drawPicture(img: HTMLImageElement, labels: HTMLElement, plan: TrialsPlan, words: PictureWords): boolean {
  const canvas = document.createElement("canvas");
  let view: FieldView;
  try {
    view = new FieldView(canvas, plan.field, true);
  } catch {
    return false;
  }
  view.resize(img.width || 640, img.height || 300);
  const nHerders = plan.paired ? 2 : 1;
  view.setCounts(PICTURE.cows.length, nHerders);
  PICTURE.cows.forEach((c, i) => view.placeCow(i, c.x, c.y, c.vx, c.vy));
  view.placeHerder(0, PICTURE.eye.x, PICTURE.eye.y, 0, false);
  if (plan.paired) {
    view.placeHerder(1, PICTURE.partner.x, PICTURE.partner.y, PICTURE.partner.heading, true);
    view.markHerder(1, words.partner, false);
  }
  // Looking at the zone's centre, a little down.
  const yaw = Math.atan2(-PICTURE.eye.x, -PICTURE.eye.y);
  view.setEye(PICTURE.eye.x, PICTURE.eye.y, yaw, -0.12);
  view.render();
  const at = (x: number, y: number, height: number, text: string, cls: string): string => {
    const s = view.seen(x, y, height);
    if (s.behind || Math.abs(s.x) > 1 || Math.abs(s.y) > 1) return "";
    return `<span class="picture-label ${cls}" style="left:${(((s.x + 1) / 2) * 100).toFixed(1)}%;top:${(((1 - s.y) / 2) * 100).toFixed(1)}%">${esc(text)}</span>`;
  };
  const c = PICTURE.cows[0];
  labels.innerHTML = at(0, 0, 1.6, words.zone, "zone") + at(c.x, c.y, 1.8, words.cows, "cows");
  img.src = canvas.toDataURL("image/png");
  // Drawn once: the context is not needed any more (a redraw of the page draws it again).
  view.renderer.dispose();
  view.renderer.forceContextLoss();
  return true;
}
