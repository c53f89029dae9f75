// The replay screen (/admin/replay/{trial}): every logged tick of a trial on the
// bird's-eye view, played, scrubbed, with trails, on the field the server names.

import { drawBirdseye, type Frame } from "../birdseye";
import { esc } from "../html";
import type { ReplayTick, TrialReplay } from "../protocol";
import { adminApi } from "./api";

/** The replay page's text and controls, as HTML. */
export function replayHtml(t: TrialReplay): string {
  return `<main class="page admin wide"><p><a href="/admin">← admin</a></p>
    <h1>Replay of trial ${t.trial_id}</h1>
    <p>${esc(t.condition_source)} #${t.condition_trial_id} · ${esc(t.herders.join(", "))} · ${esc(t.outcome)} in ${t.duration_s === null ? "?" : t.duration_s.toFixed(1)} s</p>
    <canvas id="replay" width="800" height="600"></canvas>
    <p class="controls"><button id="play">play</button>
      <input id="scrub" type="range" min="0" max="${Math.max(0, t.ticks.length - 1)}" value="0" style="width: 420px">
      <span id="clock">0.0 s</span>
      <label>speed <select id="speed"><option>0.5</option><option selected>1</option><option>2</option><option>4</option><option>8</option></select></label>
      <label><input type="checkbox" id="trails" checked> trails</label></p>
    <details><summary>${t.events.length} events</summary><pre>${esc(t.events.map((e) => `${e.tick ?? "-"}\t${e.kind}\t${JSON.stringify(e.data)}`).join("\n"))}</pre></details></main>`;
}

/** A logged tick as the bird's-eye view draws it. */
export function tickFrame(tick: ReplayTick): Frame {
  return {
    herders: tick[1].map((h) => ({ x: h[0], y: h[1], heading: h[2] })),
    targets: tick[2].map((g) => ({ x: g[0], y: g[1], contained: g[4] })),
  };
}

export async function replayPage(app: HTMLElement, id: number): Promise<void> {
  const r = await adminApi.trial(id);
  if (!r.ok) {
    app.innerHTML = `<main class="page admin"><h1>Replay</h1><p>${esc(r.error.error)}</p></main>`;
    return;
  }
  const t = r.data;
  const ticks = t.ticks;
  app.innerHTML = replayHtml(t);
  const cv = app.querySelector("#replay") as HTMLCanvasElement;
  const scrub = app.querySelector("#scrub") as HTMLInputElement;
  const play = app.querySelector("#play") as HTMLButtonElement;
  const speed = app.querySelector("#speed") as HTMLSelectElement;
  const trailsBox = app.querySelector("#trails") as HTMLInputElement;
  let i = 0, playing = false, last = performance.now(), acc = 0;
  const show = () => {
    const tick = ticks[i];
    if (!tick) return drawBirdseye(cv, t.field, null);
    const trails: [number, number][][] = trailsBox.checked
      ? tick[1].map((_, h) => ticks.slice(0, i + 1).map((k) => [k[1][h][0], k[1][h][1]] as [number, number])) : [];
    drawBirdseye(cv, t.field, tickFrame(tick), trails);
    scrub.value = String(i);
    app.querySelector("#clock")!.textContent = `${(tick[0] * t.dt).toFixed(1)} s`;
    document.body.dataset.replayTick = String(tick[0]);
  };
  const loop = (now: number) => {
    if (playing) {
      acc += ((now - last) / 1000) * Number(speed.value);
      const steps = Math.floor(acc / t.dt);
      acc -= steps * t.dt;
      i = Math.min(ticks.length - 1, i + steps);
      if (i >= ticks.length - 1) {
        playing = false;
        play.textContent = "play";
      }
      show();
    }
    last = now;
    requestAnimationFrame(loop);
  };
  play.onclick = () => {
    if (i >= ticks.length - 1) i = 0;
    playing = !playing;
    play.textContent = playing ? "pause" : "play";
  };
  scrub.oninput = () => {
    i = Number(scrub.value);
    show();
  };
  trailsBox.onchange = show;
  show();
  requestAnimationFrame(loop);
}
