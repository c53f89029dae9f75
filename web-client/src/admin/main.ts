// The admin app (/admin): login, then one page of screens — studies and slots
// (studies.ts), learned co-herders (models.ts), live rooms with a live bird's-eye view
// (rooms.ts), participants (participants.ts), trials with export links (trials.ts) —
// and the replay of a trial (replay.ts). Every call goes through api.ts.

import { esc } from "../html";
import { diskLine } from "./format";
import { adminApi, dataOr } from "./api";
import { modelsTable } from "./models";
import { participantsTable } from "./participants";
import { replayPage } from "./replay";
import { LiveView, roomsTable } from "./rooms";
import { SHIPPED_STUDIES, loadStudies } from "./studies";
import { trialsTable } from "./trials";

export async function adminApp(app: HTMLElement): Promise<void> {
  const replay = /^\/admin\/replay\/(\d+)$/.exec(location.pathname);
  const me = await adminApi.me();
  if (!me.ok) return login(app);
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
    const r = await adminApi.login({ name: f("name"), password: f("password") });
    if (!r.ok) {
      app.querySelector(".error")!.textContent = r.error.error;
      return;
    }
    void adminApp(app);
  };
}

async function dashboard(app: HTMLElement, name: string): Promise<void> {
  const exportAll = (format: string, label: string) => `<a href="/api/admin/export?format=${format}">${label}</a>`;
  app.innerHTML = `<main class="page admin wide">
    <p class="right">${esc(name)} · <a href="#" id="logout">log out</a></p>
    <h1>Corral — lab admin</h1>
    <p id="disk" class="small"></p>
    <section><h2>Studies</h2>
      <p><select id="shipped">${SHIPPED_STUDIES.map((f) => `<option>${esc(f)}</option>`).join("")}</select>
      <button id="create-study">Create study from shipped design</button></p>
      <details><summary>…or from a study file (TOML)</summary><textarea id="study-toml" rows="10" placeholder="name = ...&#10;seed = ...&#10;[[blocks]] ..."></textarea>
      <p><button id="create-toml">Create study from this file</button> <span class="error" id="study-error"></span></p></details>
      <div id="studies"></div></section>
    <section><h2>Learned co-herders</h2><p>Name them in a study's <code>aa_conditions</code> as <code>policy = "onnx:NAME"</code>.</p><div id="models"></div></section>
    <section><h2>Live rooms</h2><p id="rooms-error" class="error" role="alert"></p><div id="rooms"></div><div id="live-caption" class="live-caption hidden"></div><canvas id="live" width="480" height="360" class="hidden"></canvas></section>
    <section><h2>Participants</h2><div id="participants"></div></section>
    <section><h2>Trials</h2><p>Export everything: ${exportAll("tidy", "tidy CSV")} · ${exportAll("parquet", "Parquet")} ·
      ${exportAll("unity", "Unity layout")} · ${exportAll("jsonl", "JSON lines")} (zip, with codebook)</p>
      <div id="trials"></div></section>
  </main>`;
  const studies = app.querySelector<HTMLElement>("#studies")!;
  app.querySelector("#logout")!.addEventListener("click", async (e) => {
    e.preventDefault();
    await adminApi.logout();
    location.reload();
  });
  app.querySelector("#create-study")!.addEventListener("click", async () => {
    const file = (app.querySelector("#shipped") as HTMLSelectElement).value;
    const r = await adminApi.createStudy({ file, toml: null });
    if (!r.ok) alert(r.error.error);
    await loadStudies(studies);
  });
  app.querySelector("#create-toml")!.addEventListener("click", async () => {
    const toml = (app.querySelector("#study-toml") as HTMLTextAreaElement).value;
    const r = await adminApi.createStudy({ file: null, toml });
    app.querySelector("#study-error")!.textContent = r.ok ? "" : r.error.error;
    if (r.ok) await loadStudies(studies);
  });
  const live = new LiveView(app.querySelector("#live") as HTMLCanvasElement, app.querySelector("#live-caption") as HTMLElement);
  const loadLive = async () => {
    const status = await adminApi.status();
    if (status.ok) app.querySelector("#disk")!.innerHTML = diskLine(status.data);
    const rooms = dataOr(await adminApi.rooms(), []);
    app.querySelector("#rooms")!.innerHTML = roomsTable(rooms);
    const roomOf = (b: HTMLElement) => rooms.find((r) => r.room_id === Number(b.closest("tr")!.dataset.room))!;
    app.querySelectorAll<HTMLButtonElement>(".watch").forEach((b) => (b.onclick = () => { const r = roomOf(b); live.watch(b.dataset.token!, r.room_id, r.seat_labels); }));
    app.querySelectorAll<HTMLButtonElement>(".message").forEach((b) => (b.onclick = async () => {
      const r = roomOf(b);
      const text = prompt(`A message to everyone in room ${r.room_id} (shown over their game, logged):`);
      if (!text) return;
      const a = await adminApi.messageRoom(r.room_id, { text });
      app.querySelector("#rooms-error")!.textContent = a.ok ? "" : a.error.error;
    }));
    app.querySelectorAll<HTMLButtonElement>(".end").forEach((b) => (b.onclick = async () => {
      const r = roomOf(b);
      const reason = prompt(`End room ${r.room_id} now? Its trial is interrupted and its participants go to their ending page. Why (logged)?`);
      if (!reason) return;
      const a = await adminApi.endRoom(r.room_id, { reason });
      app.querySelector("#rooms-error")!.textContent = a.ok ? "" : a.error.error;
      await loadLive();
    }));
    // The live view only while there is something to show.
    if (live.room !== null && !rooms.some((r) => r.room_id === live.room && !r.finished)) live.stop();
    app.querySelector("#participants")!.innerHTML = participantsTable(dataOr(await adminApi.participants(), []));
    app.querySelector("#trials")!.innerHTML = trialsTable(dataOr(await adminApi.trials(), []));
  };
  app.querySelector("#models")!.innerHTML = modelsTable(dataOr(await adminApi.models(), []));
  await loadStudies(studies);
  await loadLive();
  setInterval(() => void loadLive(), 2000);
}
