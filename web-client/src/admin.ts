// The admin app (/admin): login, studies and slots, live monitor with a live bird's-eye
// view, participants, trials with replay, export. Every call goes to /api/admin/*,
// which needs the session cookie; changes carry the CSRF token.

import { drawBirdseye, type Frame } from "./birdseye";
import { renderPage, type FlowView } from "./flow";
import { PROTOCOL_VERSION, type ServerMsg } from "./protocol";

const FIELD = { half_width: 60, half_depth: 45, cz_radius: 4 };
let csrf = "";
const esc = (s: unknown) => String(s ?? "").replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" })[c]!);

/** A moment as date, time and time zone, in the admin's locale ("15 Dec 2026, 14:05 CET"). */
function when(t: number | string | null | undefined): string {
  if (t === null || t === undefined || t === "") return "";
  const d = typeof t === "number" ? new Date(t * 1000) : new Date(t);
  if (Number.isNaN(d.getTime())) return String(t);
  return d.toLocaleString(undefined, { year: "numeric", month: "short", day: "numeric", hour: "2-digit", minute: "2-digit", timeZoneName: "short" });
}

/** A link with a copy button. */
function copyable(url: string, cls = ""): string {
  return `<code class="${cls}">${esc(url)}</code><button type="button" class="copy-link" data-copy="${esc(url)}">copy</button>`;
}

function wireCopy(root: ParentNode): void {
  root.querySelectorAll<HTMLButtonElement>("button.copy-link").forEach((b) => (b.onclick = async () => {
    try {
      await navigator.clipboard.writeText(b.dataset.copy ?? "");
      b.textContent = "copied";
    } catch {
      // No clipboard here (an http page elsewhere than localhost): select the text instead.
      const code = b.previousElementSibling;
      if (code) window.getSelection()?.selectAllChildren(code);
      b.textContent = "press Ctrl+C";
    }
    setTimeout(() => (b.textContent = "copy"), 2000);
  }));
}

/** A study's pages as its participants see them, one at a time. */
async function preview(div: HTMLElement, id: number, lang?: string): Promise<void> {
  const r = await api(`studies/${id}/preview${lang ? `?lang=${encodeURIComponent(lang)}` : ""}`);
  const tabs = div.querySelector(".preview-tabs") as HTMLElement;
  const frame = div.querySelector(".preview-frame") as HTMLElement;
  if (!r.ok) {
    frame.textContent = r.data?.error ?? "no preview";
    return;
  }
  const pages = r.data as { page: string; view: FlowView }[];
  const langs = pages[0]?.view.languages ?? [];
  tabs.innerHTML = (langs.length > 1 ? `<select class="preview-lang">${langs.map((l) => `<option${l === pages[0].view.language ? " selected" : ""}>${esc(l)}</option>`).join("")}</select> ` : "")
    + pages.map((p, i) => `<button type="button" data-i="${i}">${esc(p.page)}</button>`).join("");
  const show = (i: number) => {
    tabs.querySelectorAll("button").forEach((b) => b.classList.toggle("on", b.dataset.i === String(i)));
    renderPage(frame, pages[i].view, true);
  };
  tabs.querySelectorAll<HTMLButtonElement>("button").forEach((b) => (b.onclick = () => show(Number(b.dataset.i))));
  const sel = tabs.querySelector<HTMLSelectElement>(".preview-lang");
  if (sel) sel.onchange = () => void preview(div, id, sel.value);
  show(0);
}

async function api(path: string, body?: unknown): Promise<{ ok: boolean; status: number; data: any }> {
  const r = await fetch(`/api/admin/${path}`, body === undefined ? {} : {
    method: "POST", headers: { "content-type": "application/json", "x-csrf-token": csrf }, body: JSON.stringify(body),
  });
  const data = r.headers.get("content-type")?.includes("json") ? await r.json() : null;
  return { ok: r.ok, status: r.status, data };
}

export async function adminApp(app: HTMLElement): Promise<void> {
  const replay = /^\/admin\/replay\/(\d+)$/.exec(location.pathname);
  const me = await api("me");
  if (!me.ok) return login(app);
  csrf = me.data.csrf;
  if (replay) return replayPage(app, Number(replay[1]));
  return dashboard(app, me.data.name);
}

function login(app: HTMLElement): void {
  app.innerHTML = `<main class="page admin"><h1>Corral — lab admin</h1>
    <form class="fields"><label>Name <input name="name" autocomplete="username" required></label>
    <label>Password <input name="password" type="password" autocomplete="current-password" required></label>
    <p><button type="submit">Log in</button></p><p class="error"></p></form></main>`;
  const form = app.querySelector("form")!;
  form.onsubmit = async (e) => {
    e.preventDefault();
    const f = (n: string) => (form.querySelector(`[name=${n}]`) as HTMLInputElement).value;
    const r = await fetch("/api/admin/login", { method: "POST", headers: { "content-type": "application/json" }, body: JSON.stringify({ name: f("name"), password: f("password") }) });
    if (!r.ok) {
      app.querySelector(".error")!.textContent = (await r.json()).error;
      return;
    }
    void adminApp(app);
  };
}

async function dashboard(app: HTMLElement, name: string): Promise<void> {
  app.innerHTML = `<main class="page admin wide">
    <p class="right">${esc(name)} · <a href="#" id="logout">log out</a></p>
    <h1>Corral — lab admin</h1>
    <section><h2>Studies</h2>
      <p><select id="shipped"><option>human-aa.toml</option><option>demo.toml</option><option>human-human.toml</option><option>multi-target.toml</option><option>single-target.toml</option></select>
      <button id="create-study">Create study from shipped design</button></p>
      <details><summary>…or from a study file (TOML)</summary><textarea id="study-toml" rows="10" placeholder="name = ...&#10;seed = ...&#10;[[blocks]] ..."></textarea>
      <p><button id="create-toml">Create study from this file</button> <span class="error" id="study-error"></span></p></details>
      <div id="studies"></div></section>
    <section><h2>Learned co-herders</h2><p>Name them in a study's <code>aa_conditions</code> as <code>policy = "onnx:NAME"</code>.</p><div id="models"></div></section>
    <section><h2>Live rooms</h2><div id="rooms"></div><canvas id="live" width="480" height="360" class="hidden"></canvas></section>
    <section><h2>Participants</h2><div id="participants"></div></section>
    <section><h2>Trials</h2><p>Export everything: <a href="/api/admin/export?format=tidy">tidy CSV</a> · <a href="/api/admin/export?format=parquet">Parquet</a> ·
      <a href="/api/admin/export?format=unity">Unity layout</a> · <a href="/api/admin/export?format=jsonl">JSON lines</a> (zip, with codebook)</p>
      <div id="trials"></div></section>
  </main>`;
  app.querySelector("#logout")!.addEventListener("click", async (e) => {
    e.preventDefault();
    await api("logout", {});
    location.reload();
  });
  app.querySelector("#create-study")!.addEventListener("click", async () => {
    const file = (app.querySelector("#shipped") as HTMLSelectElement).value;
    const r = await api("studies", { file });
    if (!r.ok) alert(r.data.error);
    await loadStudies();
  });
  app.querySelector("#create-toml")!.addEventListener("click", async () => {
    const toml = (app.querySelector("#study-toml") as HTMLTextAreaElement).value;
    const r = await api("studies", { toml });
    app.querySelector("#study-error")!.textContent = r.ok ? "" : r.data.error;
    if (r.ok) await loadStudies();
  });
  const loadStudies = async () => {
    const r = await api("studies");
    const rows = await Promise.all((r.data as any[]).map(async (s) => ({ s, d: (await api(`studies/${s.study_id}`)).data })));
    app.querySelector("#studies")!.innerHTML = rows.map(({ s, d }) => `
      <div class="study" data-study="${s.study_id}"><h3>${esc(s.name)} <small>#${s.study_id} · ${s.participants} participants</small></h3>
      <p>Study link: ${copyable(location.origin + s.link, "study-link")} · export this study: <a href="/api/admin/export?format=tidy&study=${s.study_id}">tidy</a> · <a href="/api/admin/export?format=parquet&study=${s.study_id}">Parquet</a> · <a href="/api/admin/export?format=unity&study=${s.study_id}">Unity</a></p>
      <p>Slots: ${d.slots.map((sl: any) => `${copyable(location.origin + sl.link, "slot-link")} (capacity ${sl.capacity}, ${esc(when(sl.starts_at))} to ${esc(when(sl.ends_at))})`).join("<br>") || "none"}</p>
      <p class="small">Created ${esc(when(s.created_at))}. Redirects at the end apply to Prolific participants only; lab-link participants see their code.</p>
      <details class="preview"><summary>Preview every page</summary><div class="preview-tabs"></div><div class="preview-frame"></div></details>
      <p><label>capacity <input type="number" class="cap" value="2" min="1"></label> <label>minutes <input type="number" class="mins" value="60" min="1"></label>
      <button class="add-slot">Schedule a slot (now)</button></p>
      <details><summary>Assignments (${d.assignments.length} given; next: ${d.upcoming.slice(0, 3).map((u: any) => `session ${u.session}: AA ${esc(d.design.aa_conditions[u.aa_condition]?.name ?? "–")}${u.swap ? ", swapped" : ""}`).join("; ")})</summary>
      <table><tr><th>session</th><th>participant</th><th>step</th><th>AA condition</th><th>swap</th><th>orders</th></tr>
      ${d.assignments.map((a: any) => `<tr><td>${a.session}</td><td>${a.participant_id}</td><td>${esc(a.step)}</td><td>${esc(d.design.aa_conditions[a.assignment.aa_condition]?.name ?? "–")}</td><td>${a.assignment.swap}</td><td>${a.assignment.blocks.map((b: any) => esc(b[1].join(" "))).join(" | ")}</td></tr>`).join("")}</table></details></div>`).join("");
    wireCopy(app.querySelector("#studies")!);
    app.querySelectorAll<HTMLDetailsElement>("details.preview").forEach((det) => det.addEventListener("toggle", () => {
      const div = det.closest(".study") as HTMLElement;
      if (det.open && !det.dataset.loaded) {
        det.dataset.loaded = "1";
        void preview(det, Number(div.dataset.study));
      }
    }));
    app.querySelectorAll<HTMLButtonElement>(".add-slot").forEach((b) => (b.onclick = async () => {
      const div = b.closest(".study") as HTMLElement;
      const cap = Number((div.querySelector(".cap") as HTMLInputElement).value);
      const mins = Number((div.querySelector(".mins") as HTMLInputElement).value);
      const r = await api(`studies/${div.dataset.study}/slots`, { capacity: cap, duration_s: mins * 60 });
      if (!r.ok) alert(r.data.error);
      await loadStudies();
    }));
  };
  let watching: WebSocket | null = null;
  let watchedRoom: number | null = null;
  const unwatch = () => {
    watching?.close();
    watching = null;
    watchedRoom = null;
    app.querySelector("#live")!.classList.add("hidden");
  };
  const watch = (token: string, room: number) => {
    watching?.close();
    watchedRoom = room;
    const cv = app.querySelector("#live") as HTMLCanvasElement;
    cv.classList.remove("hidden");
    const ws = new WebSocket((location.protocol === "https:" ? "wss://" : "ws://") + location.host + "/ws");
    watching = ws;
    let trails: [number, number][][] = [];
    ws.onopen = () => ws.send(JSON.stringify({ type: "hello", version: PROTOCOL_VERSION, token }));
    ws.onclose = () => { if (watching === ws) unwatch(); };
    ws.onmessage = (ev) => {
      const m = JSON.parse(ev.data) as ServerMsg;
      if (m.type === "trial_start") trails = [];
      if (m.type === "ping") ws.send(JSON.stringify({ type: "pong", server_time_ms: m.server_time_ms, client_time_ms: Date.now() }));
      if (m.type === "snapshot") {
        if (m.phase === "running") m.herders.forEach((h, i) => (trails[i] = trails[i] ?? []).push([h.x, h.y]));
        drawBirdseye(cv, FIELD, m as Frame, trails);
      }
    };
  };
  const loadLive = async () => {
    const rooms = (await api("rooms")).data as any[];
    app.querySelector("#rooms")!.innerHTML = `<table class="rooms"><tr><th>room</th><th>kind</th><th>phase</th><th>trial</th><th>tick lateness p50 / p99 / max (ms)</th><th>seats (RTT)</th><th></th></tr>
      ${rooms.map((r) => `<tr data-room="${r.room_id}"><td>${r.room_id}</td><td>${esc(r.kind)}</td><td>${esc(r.phase)}${r.end_reason ? ` (${esc(r.end_reason)})` : ""}</td><td>${r.finished ? `${r.n_trials} / ${r.n_trials}` : `${Math.min(r.trial_index + 1, r.n_trials)} / ${r.n_trials}`}</td>
        <td>${r.lateness.p50_ms.toFixed(2)} / ${r.lateness.p99_ms.toFixed(2)} / ${r.lateness.max_ms.toFixed(2)}</td>
        <td>${r.seats.map((s: any) => `${s.kind === "human" ? (s.connected ? "●" : "○") : "AA"} ${s.rtt_ms == null ? "" : s.rtt_ms.toFixed(1) + " ms"}`).join(", ")}</td>
        <td>${r.finished ? "" : `<button class="watch" data-token="${r.spectator_token}">watch</button>`}</td></tr>`).join("")}</table>`;
    app.querySelectorAll<HTMLButtonElement>(".watch").forEach((b) => (b.onclick = () => watch(b.dataset.token!, Number(b.closest("tr")!.dataset.room))));
    // The live view only while there is something to show.
    if (watchedRoom !== null && !rooms.some((r) => r.room_id === watchedRoom && !r.finished)) unwatch();
    const ps = (await api("participants")).data as any[];
    const std = ["age", "gender", "handedness", "gaming"];
    const cond = (c: any) => (c ? `session ${c.session}${c.aa_condition ? ` · ${esc(c.aa_condition)}` : ""}${c.swap ? " · swapped" : ""}` : "");
    app.querySelector("#participants")!.innerHTML = `<table class="participants"><tr><th>id</th><th>flow</th><th>entry</th><th>step</th><th>consent</th><th>age</th><th>gender</th><th>hand</th><th>games</th><th>other answers</th><th>condition</th><th>room</th><th>ending</th><th>code</th><th>started</th><th>ended</th></tr>
      ${ps.map((p) => `<tr data-participant="${p.participant_id}"><td>${p.participant_id}</td><td>${esc(p.flow)}${p.language && p.language !== "en" ? ` (${esc(p.language)})` : ""}</td><td>${esc(p.entry)}${p.prolific_pid ? " " + esc(p.prolific_pid) : ""}</td><td>${esc(p.step)}</td><td>${p.consent_at ? "yes" : ""}</td>
        <td>${esc(p.demographics?.age)}</td><td>${esc(p.demographics?.gender)}</td><td>${esc(p.demographics?.handedness)}</td><td>${esc(p.demographics?.gaming)}</td>
        <td>${esc(Object.entries(p.demographics ?? {}).filter(([k]) => !std.includes(k)).map(([k, v]) => `${k}: ${v}`).join("; "))}</td>
        <td>${cond(p.condition)}</td><td>${p.room_id ?? ""}</td><td>${esc(p.outcome)}</td><td>${p.completion_code ? `<code>${esc(p.completion_code)}</code>` : ""}</td>
        <td>${esc(when(p.created_at))}</td><td>${esc(when(p.ended_at))}</td></tr>`).join("")}</table>`;
    const ts = (await api("trials")).data as any[];
    app.querySelector("#trials")!.innerHTML = `<table class="trials"><tr><th>trial</th><th>room</th><th>condition</th><th>herders</th><th>outcome</th><th>duration</th><th></th></tr>
      ${ts.map((t) => `<tr><td>${t.trial_id}</td><td>${t.room_id}</td><td>${esc(t.condition_source)} #${t.condition_trial_id}</td><td>${esc(t.herders.join(", "))}</td><td>${esc(t.outcome)}</td>
        <td>${t.duration_s == null ? "" : t.duration_s.toFixed(1) + " s"}</td><td>${t.outcome === "running" ? "" : `<a href="/admin/replay/${t.trial_id}">replay</a>`}</td></tr>`).join("")}</table>`;
  };
  const models = (await api("models")).data as any[];
  const pct = (v: any) => (typeof v === "number" ? `${(v * 100).toFixed(0)} %` : "–");
  const med = (v: any) => (typeof v === "number" ? `${v.toFixed(1)} s` : "–");
  app.querySelector("#models")!.innerHTML = `<table class="models"><tr><th>policy</th><th>trained</th><th>steps</th><th>beside SCA: success / median</th><th>beside itself</th><th>SCA agreement</th><th>decision p99</th><th>SHA-256</th></tr>
    ${models.map((m) => { const e = m.card.evaluation ?? {}; const ps = e.partner_sca ?? {}; const pf = e.partner_self ?? {};
      return `<tr><td><code>${esc(m.policy)}</code></td><td>${esc(m.card.training?.mode)}</td><td>${(m.card.training?.steps ?? 0).toLocaleString()}</td>
      <td>${pct(ps.success_rate)} / ${med(ps.median_completion_s)}</td><td>${pct(pf.success_rate)} / ${med(pf.median_completion_s)}</td><td>${pct(ps.sca_agreement)}</td>
      <td>${m.decision_us.p99.toFixed(0)} µs</td><td><code>${esc(m.sha256.slice(0, 12))}</code></td></tr>`; }).join("")}</table>`;
  await loadStudies();
  await loadLive();
  setInterval(() => void loadLive(), 2000);
}

async function replayPage(app: HTMLElement, id: number): Promise<void> {
  const r = await api(`trials/${id}`);
  if (!r.ok) {
    app.innerHTML = `<main class="page admin"><h1>Replay</h1><p>${esc(r.data?.error)}</p></main>`;
    return;
  }
  const t = r.data;
  const ticks: [number, number[][], number[][]][] = t.ticks;
  app.innerHTML = `<main class="page admin wide"><p><a href="/admin">← admin</a></p>
    <h1>Replay of trial ${t.trial_id}</h1>
    <p>${esc(t.condition_source)} #${t.condition_trial_id} · ${esc(t.herders.join(", "))} · ${esc(t.outcome)} in ${t.duration_s == null ? "?" : t.duration_s.toFixed(1)} s</p>
    <canvas id="replay" width="800" height="600"></canvas>
    <p class="controls"><button id="play">play</button>
      <input id="scrub" type="range" min="0" max="${Math.max(0, ticks.length - 1)}" value="0" style="width: 420px">
      <span id="clock">0.0 s</span>
      <label>speed <select id="speed"><option>0.5</option><option selected>1</option><option>2</option><option>4</option><option>8</option></select></label>
      <label><input type="checkbox" id="trails" checked> trails</label></p>
    <details><summary>${t.events.length} events</summary><pre>${esc(t.events.map((e: any) => `${e.tick ?? "-"}\t${e.kind}\t${JSON.stringify(e.data)}`).join("\n"))}</pre></details></main>`;
  const cv = app.querySelector("#replay") as HTMLCanvasElement;
  const scrub = app.querySelector("#scrub") as HTMLInputElement;
  const play = app.querySelector("#play") as HTMLButtonElement;
  const speed = app.querySelector("#speed") as HTMLSelectElement;
  const trailsBox = app.querySelector("#trails") as HTMLInputElement;
  let i = 0, playing = false, last = performance.now(), acc = 0;
  const show = () => {
    const tick = ticks[i];
    if (!tick) return drawBirdseye(cv, FIELD, null);
    const frame: Frame = {
      herders: tick[1].map((h) => ({ x: h[0], y: h[1], heading: h[2] })),
      targets: tick[2].map((g) => ({ x: g[0], y: g[1], contained: Boolean(g[4]) })),
    };
    const trails: [number, number][][] = trailsBox.checked ? tick[1].map((_, h) => ticks.slice(0, i + 1).map((k) => [k[1][h][0], k[1][h][1]] as [number, number])) : [];
    drawBirdseye(cv, FIELD, frame, trails);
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
