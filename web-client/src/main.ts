// The participant app. `/play`: a demo without a study — alone, or with an artificial
// partner; `/play?token=...` joins a seat handed out by the server (reloads resume it).

import { adminApp } from "./admin/main";
import { Flow, plainPage } from "./flow";
import { Game } from "./game";
import { keysText, loadKeyLabels } from "./keys";
import type { ApiError, OpenedRoom } from "./protocol";
import { esc } from "./html";
import "./style.css";

const app = document.getElementById("app")!;
const wsUrl = (location.protocol === "https:" ? "wss://" : "ws://") + location.host + "/ws";

function landing(): void {
  app.innerHTML = `
    <main class="page">
      <h1>Corral</h1>
      <p>Herd the cows into the red zone, in first person.</p>
      <p class="choices">
        <button id="solo">Play alone</button>
        <button id="aa">Play with an artificial partner</button>
      </p>
      <p><a href="/join">Take part as a participant</a> (consent, a few questions, practice, then trials with a partner)</p>
      <p><a href="/demo">Watch two artificial herders (bird's-eye)</a></p>
      <p class="small">Click the view to look around with the mouse; move with <span class="move-keys">${esc(keysText())}</span>.</p>
    </main>`;
  void loadKeyLabels().then(() => app.querySelector(".move-keys")?.replaceChildren(keysText()));
  document.getElementById("solo")!.onclick = () => openRoom({ kind: "solo", trials: "1-5" });
  document.getElementById("aa")!.onclick = () => openRoom({ kind: "human-aa", trials: "7-12" });
}

async function openRoom(req: Record<string, unknown>): Promise<void> {
  const resp = await fetch("/api/rooms", { method: "POST", headers: { "content-type": "application/json" }, body: JSON.stringify(req) });
  const body: unknown = await resp.json().catch(() => null);
  if (!resp.ok) {
    plainPage(app, "Could not start", (body as ApiError | null)?.error || resp.statusText, "");
    return;
  }
  const token = (body as OpenedRoom).seats.find((s) => s.token)?.token;
  if (!token) {
    plainPage(app, "Could not start", "The room has no seat for a participant.", "");
    return;
  }
  const url = new URL(location.href);
  url.pathname = "/play";
  url.searchParams.set("token", token);
  history.replaceState(null, "", url);
  play(token);
}

function play(token: string): void {
  const game = new Game(app, wsUrl, token);
  game.start();
}

const params = new URLSearchParams(location.search);
const token = params.get("token");
// Any /p/ address is a participant's: a whole one opens their flow, a cut or mistyped
// one gets a page that says so (never the public demo page).
const participant = /^\/p\/([0-9a-fA-F]{32})\/?$/.exec(location.pathname);
if (location.pathname.startsWith("/admin")) void adminApp(app);
else if (participant) new Flow(app, participant[1].toLowerCase(), wsUrl).start();
else if (location.pathname === "/p" || location.pathname.startsWith("/p/")) {
  document.body.dataset.step = "broken";
  plainPage(app, "This link does not work",
    "The address you opened is incomplete: a participant link ends in 32 letters and digits. Please open the link again from where you got it (for example the study page or your e-mail), making sure the whole address is copied.",
    "Questions or problems? Contact the researcher who gave you the link (on Prolific: send them a message there).");
}
else if (location.pathname.startsWith("/play") && token) play(token);
else if (location.pathname.startsWith("/play") && params.get("mode")) {
  const mode = params.get("mode");
  void openRoom(mode === "aa" ? { kind: "human-aa", trials: "7-12" } : { kind: "solo", trials: "1-5" });
} else landing();
