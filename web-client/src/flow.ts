// The participant flow at /p/{token}: every step is asked of and validated by the
// server, so a reload anywhere comes back to the same step. The words are the study's
// (its texts in Markdown, rendered and sanitised by the server; its questionnaire; the
// pages' words in the participant's language). Every refusal gets a page that says what
// happened, what to do and whom to contact; a tab left behind says so in plain words.

import { Game } from "./game";
import { drawPicture } from "./picture";
import { esc } from "./html";
import { MOVE_CODES, fillKeys, keyLabel, learnKey, loadKeyLabels, notQwerty, type MoveCode } from "./keys";
import type { ApiError, FlowAnswer, FlowView, QuestionView, QuestionnaireAnswer } from "./protocol";

export type { FlowView };

const PNTS = "prefer not to say";

/** Fills `{name}` in a page word. */
export function fill(s: string, vars: Record<string, string | number> = {}): string {
  return s.replace(/\{(\w+)\}/g, (m, k) => (k in vars ? String(vars[k]) : m));
}

/** English words for pages shown before the server has said anything (a broken link). */
const FALLBACK: Record<string, string> = {
  broken_title: "This link does not work",
  broken_text: "The address you opened is incomplete or not one we know. Please open the link again from where you got it (for example the study page or your e-mail), making sure the whole address is copied.",
  contact_none: "Questions or problems? Contact the researcher who gave you the link (on Prolific: send them a message there).",
  error_title: "Something went wrong",
  error_text: "The study could not continue because of a problem on our side. Please try again in a minute.",
  offline: "The study's server cannot be reached. Check your internet connection and try again.",
  reload: "Try again",
};

/** What the pairing did, for tests (window.__corralPaired). */
export interface PairedSignal { at: number; title: string; chimed: boolean; notified: boolean }

/** A short two-note chime (Web Audio; allowed once the page has had a click, as every
 * participant's has by the lobby). Returns whether it played. */
export function chime(): boolean {
  const AC = window.AudioContext ?? (window as unknown as { webkitAudioContext?: typeof AudioContext }).webkitAudioContext;
  if (!AC) return false;
  try {
    const ctx = new AC();
    const g = ctx.createGain();
    g.connect(ctx.destination);
    for (const [f, t] of [[660, 0], [880, 0.16]]) {
      const o = ctx.createOscillator();
      o.frequency.value = f;
      const n = ctx.createGain();
      n.gain.setValueAtTime(0.0001, ctx.currentTime + t);
      n.gain.exponentialRampToValueAtTime(0.25, ctx.currentTime + t + 0.02);
      n.gain.exponentialRampToValueAtTime(0.0001, ctx.currentTime + t + 0.3);
      o.connect(n).connect(g);
      o.start(ctx.currentTime + t);
      o.stop(ctx.currentTime + t + 0.32);
    }
    setTimeout(() => void ctx.close(), 800);
    return true;
  } catch {
    return false;
  }
}

/** The partner arrived: the tab's title says so until the participant looks at it again,
 * a chime, and (when the participant allowed it and is looking elsewhere) a notification. */
export function announcePaired(title: string, body: string): PairedSignal {
  const before = document.title;
  document.title = title;
  const restore = () => {
    if (document.hidden) return;
    document.title = before;
    document.removeEventListener("visibilitychange", restore);
    window.removeEventListener("focus", restore);
  };
  document.addEventListener("visibilitychange", restore);
  window.addEventListener("focus", restore);
  if (!document.hidden && document.hasFocus()) setTimeout(restore, 4000);
  let notified = false;
  if (typeof Notification !== "undefined" && Notification.permission === "granted" && (document.hidden || !document.hasFocus())) {
    try {
      const n = new Notification(title, { body, tag: "corral-paired" });
      n.onclick = () => { window.focus(); n.close(); };
      notified = true;
    } catch {
      // (Some browsers allow notifications only from a service worker.)
    }
  }
  const signal = { at: performance.now(), title, chimed: chime(), notified };
  (window as unknown as { __corralPaired: PairedSignal }).__corralPaired = signal;
  return signal;
}

/** Renders one page of a study into `root`: the participant's pages, or (`preview`) the
 * admin's preview of them, where nothing is sent. */
export function renderPage(root: HTMLElement, v: FlowView, preview = false): void {
  const s = (k: string, vars?: Record<string, string | number>) => fill(v.strings[k] ?? FALLBACK[k] ?? k, vars);
  const html = (h: string | null) => fillKeys(h ?? "");
  const progress = v.steps.includes(v.step) && !["debrief", "done"].includes(v.step)
    ? s("progress", { n: v.steps.indexOf(v.step) + 1, total: v.steps.length - 2 }) : "";
  const langs = v.languages.length > 1 && v.step === "consent"
    ? `<label class="lang">${esc(s("language"))} <select name="language">${v.languages.map((l) => `<option${l === v.language ? " selected" : ""}>${esc(l)}</option>`).join("")}</select></label>` : "";
  const page = (title: string, body: string) => {
    root.innerHTML = `<main class="page" lang="${esc(v.language)}"><div class="top"><div class="progress">${esc(progress)}</div>${langs}</div>
      <p class="notice hidden"></p><h1>${esc(title)}</h1>${body}<p class="error" role="alert"></p>
      <p class="contact small">${esc(v.contact)}</p></main>`;
  };
  switch (v.step) {
    case "consent":
      page(s("consent_title"), `${v.consent_facts.length ? `<dl class="facts">${v.consent_facts.map((f) => `<dt>${esc(f.label)}</dt><dd>${esc(f.value)}</dd>`).join("")}</dl>` : ""}<div class="text">${html(v.html)}</div>
        <form><label class="agree"><input type="checkbox" name="agree"> ${esc(s("agree_label"))}</label>
        <p><button type="submit">${esc(s("continue"))}</button>
        <button type="button" class="secondary" id="disagree">${esc(s("disagree"))}</button></p></form>
        <div class="confirm hidden"><p>${esc(s("disagree_confirm"))}</p>
        <p><button type="button" class="danger" id="disagree-yes">${esc(s("disagree_yes"))}</button>
        <button type="button" class="secondary" id="disagree-back">${esc(s("back"))}</button></p></div>`);
      break;
    case "demographics":
      page(s("questions_title"), `<div class="text">${html(v.html)}</div><form class="fields" novalidate>
        ${(v.questions ?? []).map((q) => questionHtml(q, s)).join("")}
        <p class="small">${esc(s("required_note"))}</p>
        <p><button type="submit">${esc(s("continue"))}</button></p></form>`);
      break;
    case "instructions": {
      const plan = v.trials_plan;
      const outline = plan ? `<p class="plan">${esc(s("instructions_plan", { trials: plan.trials, seconds: Math.round(plan.longest_s) }))}</p>` : "";
      const picture = plan ? `<figure class="picture"><div class="picture-box"><img width="640" height="300" alt="${esc(s("picture_caption"))}"><div class="picture-labels"></div></div>
        <figcaption class="small">${esc(s("picture_caption"))}</figcaption></figure>` : "";
      page(s("instructions_title"), `${picture}<div class="text">${html(v.html)}</div>${outline}
        <form><button type="submit">${esc(s("understand"))}</button></form>`);
      if (plan) {
        const fig = root.querySelector<HTMLElement>(".picture")!;
        const ok = drawPicture(fig.querySelector("img")!, fig.querySelector(".picture-labels")!, plan, { zone: s("picture_zone"), cows: s("picture_cows"), partner: s("picture_partner") });
        if (!ok) fig.remove();
      }
      break;
    }
    case "controls":
      page(s("controls_title"), `<p class="controls-text">${esc(fillKeys(s("controls_text")))}</p>
        <p class="small controls-layout${notQwerty() ? "" : " hidden"}">${esc(s("controls_layout"))}</p>
        <div class="keys">${MOVE_CODES.map((c) => `<kbd data-code="${c}">${esc(keyLabel(c))}</kbd>`).join("")}<span class="mouse-seen">${esc(s("mouse"))}</span></div>
        <div class="check-box">${esc(s("controls_box"))}</div>
        <form><button type="submit" disabled>${esc(s("continue"))}</button></form>`);
      break;
    case "lobby": {
      const waited = Math.max(0, v.lobby_waited_s ?? 0);
      const left = Math.max(0, v.lobby_timeout_s - waited);
      const notify = typeof Notification === "undefined" ? "off" : Notification.permission === "granted" ? "on" : Notification.permission === "denied" ? "off" : "ask";
      page(s("lobby_title"), `<div class="text">${html(v.html)}</div>
        <div class="lobby-progress"><span class="spinner" aria-hidden="true"></span>
        <progress max="${v.lobby_timeout_s}" value="${Math.min(waited, v.lobby_timeout_s)}"></progress></div>
        <p class="lobby-wait">${esc(s("lobby_wait", { seconds: Math.ceil(left) }))}</p>
        <p class="lobby-notify small">${notify === "ask" ? `<button type="button" class="secondary" id="notify">${esc(s("lobby_notify"))}</button>` : esc(s(notify === "on" ? "lobby_notify_on" : "lobby_notify_off"))}</p>`);
      break;
    }
    case "practice":
    case "trials":
      page(s("break_title"), `<div class="text">${html(v.break_html)}</div>`);
      break;
    case "debrief":
      page(s("debrief_title"), `<div class="ending">${html(v.ending_html)}</div><div class="text">${html(v.html)}</div>
        <form><label>${esc(s("comments_label"))} <textarea name="comments" rows="3" maxlength="4000"></textarea></label>
        <p><button type="submit">${esc(s("finish"))}</button></p></form>`);
      break;
    case "done": {
      const code = v.completion_code
        ? `<p>${esc(s("code_label"))}</p><p><span class="code">${esc(v.completion_code)}</span> <button type="button" class="copy secondary">${esc(s("copy"))}</button></p>` : "";
      const next = v.redirect
        ? `<p>${esc(s("redirecting"))} <a class="redirect" href="${esc(v.redirect)}">${esc(s("continue_link"))}</a></p>`
        : `<p>${esc(s("close_page"))}</p>`;
      page(v.outcome === "declined" ? s("declined_title") : s("done_title"), `<div class="ending">${html(v.ending_html)}</div>${code}${next}`);
      break;
    }
  }
  root.querySelector(".page")?.setAttribute("data-step", v.step);
  if (preview) root.querySelectorAll<HTMLButtonElement | HTMLInputElement | HTMLSelectElement | HTMLTextAreaElement>("button, input, select, textarea").forEach((e) => (e.disabled = true));
}

function questionHtml(q: QuestionView, s: (k: string) => string): string {
  const star = q.required ? ' <span class="req" aria-hidden="true">*</span>' : "";
  const help = q.help ? `<span class="help small">${esc(q.help)}</span>` : "";
  const req = q.required ? " required" : "";
  let input: string;
  if (q.type === "choice") {
    const opts = [...q.options, ...(q.prefer_not_to_say ? [{ value: PNTS, label: s("prefer_not_to_say") }] : [])];
    input = `<select name="${esc(q.id)}"${req}><option value="">${esc(s("choose"))}</option>${opts.map((o) => `<option value="${esc(o.value)}">${esc(o.label)}</option>`).join("")}</select>`;
  } else if (q.type === "number") {
    const attrs = `${q.min !== null ? ` min="${q.min}"` : ""}${q.max !== null ? ` max="${q.max}"` : ""}${q.integer ? ' step="1"' : ' step="any"'}`;
    input = `<input type="number" name="${esc(q.id)}"${attrs}${req}>`
      + (q.prefer_not_to_say ? ` <label class="pnts"><input type="checkbox" data-pnts="${esc(q.id)}"> ${esc(s("prefer_not_to_say"))}</label>` : "");
  } else {
    input = q.max_length > 200
      ? `<textarea name="${esc(q.id)}" rows="3" maxlength="${q.max_length}"${req}></textarea>`
      : `<input type="text" name="${esc(q.id)}" maxlength="${q.max_length}"${req}>`;
  }
  return `<div class="question" data-question="${esc(q.id)}"><label><span class="label">${esc(q.label)}${star}</span> ${input}</label>${help}</div>`;
}

/** A page without a study behind it (a broken link, the server unreachable). */
export function plainPage(root: HTMLElement, title: string, text: string, contact: string, retry?: () => void): void {
  root.innerHTML = `<main class="page refused"><h1>${esc(title)}</h1><p>${esc(text)}</p>
    ${retry ? `<p><button type="button" class="retry">${esc(FALLBACK.reload)}</button></p>` : ""}<p class="contact small">${esc(contact)}</p></main>`;
  if (retry) root.querySelector<HTMLButtonElement>(".retry")!.onclick = retry;
}

/** A tab that stepped back for another takes over when that one has been silent this
 * long, ms (it says "alive" every second; the server's --stale-after is 3 s). */
const TAB_SILENT_MS = 5000;

export class Flow {
  private game: Game | null = null;
  private seat: string | null = null;
  private poll: number | null = null;
  private current: string | null = null;
  private view: FlowView | null = null;
  private notice: string | null = null;
  private dormant = false;
  private channel: BroadcastChannel | null = null;
  private tabId = Math.random().toString(36).slice(2);
  /** When the tab that made this one step back was last heard from (performance.now()). */
  private activeHeardAt = 0;
  private keyListener: ((e: KeyboardEvent) => void) | null = null;

  constructor(private app: HTMLElement, private token: string, private wsUrl: string) {}

  /** Starts: claims this participant for this tab (others of the same browser step back),
   * and comes back to the server whenever the page is shown again. */
  start(): void {
    void loadKeyLabels().then(() => this.view && this.current === "controls" && this.show(this.view, true));
    if ("BroadcastChannel" in window) {
      this.channel = new BroadcastChannel(`corral-participant-${this.token}`);
      this.channel.onmessage = (ev) => {
        if (ev.data?.tab === this.tabId) return;
        if (ev.data?.type === "open") this.stepBack();
        else if (ev.data?.type === "alive") this.activeHeardAt = performance.now();
        // The tab that took over was closed (or left for another page).
        else if (ev.data?.type === "gone" && this.dormant) this.wake();
      };
      this.channel.postMessage({ type: "open", tab: this.tabId });
      // The tab in charge says so every second; a tab that stepped back takes over again
      // when it goes away (closed: "gone"; crashed or frozen: silent for TAB_SILENT_MS
      // while the waiting tab is the one being looked at), so a closed second tab never
      // strands the seat. A hidden waiting tab waits for "gone": timers of hidden tabs are
      // throttled, and two hidden tabs must not take turns.
      setInterval(() => {
        if (!this.dormant) this.channel?.postMessage({ type: "alive", tab: this.tabId });
        else if (document.visibilityState === "visible" && performance.now() - this.activeHeardAt > TAB_SILENT_MS) this.wake();
      }, 1000);
      window.addEventListener("pagehide", () => { if (!this.dormant) this.channel?.postMessage({ type: "gone", tab: this.tabId }); });
    }
    // Back/forward cache, a tab woken up: ask the server where we are.
    window.addEventListener("pageshow", (e) => { if (e.persisted && !this.dormant) void this.refresh(); });
    document.addEventListener("visibilitychange", () => {
      if (document.visibilityState === "visible" && !this.dormant && !this.game) void this.refresh();
    });
    void this.refresh();
  }

  private s(k: string, vars?: Record<string, string | number>): string {
    return fill(this.view?.strings[k] ?? FALLBACK[k] ?? k, vars);
  }

  /** Another tab of this browser opened the study: this one stops and says so. */
  private stepBack(): void {
    this.dormant = true;
    this.stopGame();
    this.stopPoll();
    this.current = null;
    document.body.dataset.step = "elsewhere";
    this.app.innerHTML = `<main class="page elsewhere"><h1>${esc(this.s("elsewhere_title"))}</h1><p>${esc(this.s("elsewhere_text"))}</p>
      <p><button type="button" class="secondary" id="here">${esc(this.s("continue_here"))}</button></p>
      <p class="contact small">${esc(this.view?.contact ?? FALLBACK.contact_none)}</p></main>`;
    this.activeHeardAt = performance.now();
    this.app.querySelector<HTMLButtonElement>("#here")!.onclick = () => this.wake();
  }

  /** This tab takes the participant back: the others step back. */
  private wake(): void {
    this.dormant = false;
    this.channel?.postMessage({ type: "open", tab: this.tabId });
    void this.refresh();
  }

  async refresh(): Promise<void> {
    if (this.dormant) return;
    let r: Response;
    try {
      r = await fetch(`/api/participants/${this.token}`, { cache: "no-store" });
    } catch {
      return this.trouble(this.s("offline"));
    }
    const body: unknown = await r.json().catch(() => null);
    if (this.dormant) return;
    if (r.status === 404) {
      this.stopGame();
      document.body.dataset.step = "broken";
      return plainPage(this.app, this.s("broken_title"), this.s("broken_text"), this.view?.contact ?? FALLBACK.contact_none);
    }
    if (!r.ok) return this.trouble(this.s((body as ApiError | null)?.code === "try_again" ? "try_again" : "error_text"));
    this.show(body as FlowView);
  }

  /** The server could not answer: say so, keep what was on the page, offer a retry. */
  private trouble(text: string): void {
    if (this.view && this.current && this.current !== "practice" && this.current !== "trials") {
      const e = this.app.querySelector<HTMLElement>(".error");
      if (e) {
        e.textContent = text;
        return;
      }
    }
    if (this.game) return; // the game shows its own connection state
    document.body.dataset.step = "trouble";
    plainPage(this.app, this.s("error_title"), text, this.view?.contact ?? FALLBACK.contact_none, () => void this.refresh());
  }

  /** Sends an answer; returns the words to show when it was not taken. */
  private async answer(payload: FlowAnswer): Promise<string | null> {
    let r: Response;
    try {
      r = await fetch(`/api/participants/${this.token}`, { method: "POST", headers: { "content-type": "application/json" }, body: JSON.stringify(payload) });
    } catch {
      return this.s("offline");
    }
    const body: unknown = await r.json().catch(() => null);
    if (r.ok) {
      this.show(body as FlowView);
      return null;
    }
    const refusal: ApiError = (body as ApiError | null) ?? { error: r.statusText };
    switch (refusal.code) {
      case "stale_step":
        // Another tab (or a double click) moved on: show where we are, and why.
        this.notice = this.s("stale");
        await this.refresh();
        return null;
      case "try_again":
        return this.s("try_again");
      case "slot_full":
      case "slot_closed":
      case "slot_not_open":
        this.stopGame();
        plainPage(this.app, this.s(refusal.code === "slot_full" ? "full_title" : refusal.code === "slot_closed" ? "closed_title" : "not_open_title"),
          this.s(refusal.code === "slot_full" ? "full_text" : refusal.code === "slot_closed" ? "closed_text" : "not_open_text", { minutes: refusal.minutes ?? "" }),
          this.view?.contact ?? FALLBACK.contact_none);
        document.body.dataset.step = "refused";
        return null;
      case "unknown_link":
        await this.refresh();
        return null;
      default:
        return r.status >= 500 ? this.s("try_again") : refusal.error || this.s("error_text");
    }
  }

  private form(submit: () => FlowAnswer | string): void {
    const form = this.app.querySelector("form");
    if (!form) return;
    form.onsubmit = async (e) => {
      e.preventDefault();
      const button = form.querySelector<HTMLButtonElement>("button[type=submit]");
      const payload = submit();
      const err = this.app.querySelector(".error") as HTMLElement;
      if (typeof payload === "string") {
        err.textContent = payload;
        return;
      }
      if (button) button.disabled = true;
      const error = await this.answer(payload);
      if (button && button.isConnected) button.disabled = false;
      if (error) (this.app.querySelector(".error") as HTMLElement | null)?.replaceChildren(error);
    };
  }

  private stopPoll(): void {
    if (this.poll !== null) clearInterval(this.poll);
    this.poll = null;
  }

  private stopGame(): void {
    this.game?.stop();
    this.game = null;
    this.seat = null;
    if (this.keyListener) window.removeEventListener("keydown", this.keyListener);
    this.keyListener = null;
  }

  private show(v: FlowView, force = false): void {
    const stepChanged = v.step !== this.current;
    // Out of the lobby into a paired block: say so where a participant who looked away sees it.
    if (this.current === "lobby" && (v.step === "practice" || v.step === "trials")) announcePaired(fill(v.strings.paired_title ?? "Your partner is here!"), fill(v.strings.paired_notification ?? ""));
    this.view = v;
    this.current = v.step;
    if (v.step !== "lobby") this.stopPoll();
    if (this.game && v.step !== "practice" && v.step !== "trials") this.stopGame();
    document.body.dataset.step = v.step;
    document.documentElement.lang = v.language;
    if (v.step === "practice" || v.step === "trials") {
      // A new room (the next block of the same step has its own seat) gets a new game.
      if (!this.game || stepChanged || v.seat_token !== this.seat) {
        this.stopGame();
        this.seat = v.seat_token;
        this.game = new Game(this.app, this.wsUrl, v.seat_token!, { strings: v.strings, breakHtml: fillKeys(v.break_html ?? "") });
        this.game.onFinished = () => setTimeout(() => void this.refresh(), 1500);
        // A seat gone for good (its room finished, the server restarted): the server says
        // where the participant is now.
        this.game.onGone = () => setTimeout(() => void this.refresh(), 1000);
        this.game.start();
      }
      return;
    }
    // A page the participant may be typing into is redrawn only when its step changed.
    if (!stepChanged && !force && v.step !== "lobby") return;
    renderPage(this.app, v);
    if (this.notice) {
      const n = this.app.querySelector<HTMLElement>(".notice")!;
      n.textContent = this.notice;
      n.classList.remove("hidden");
      this.notice = null;
    }
    const lang = this.app.querySelector<HTMLSelectElement>("select[name=language]");
    if (lang) lang.onchange = () => void this.answer({ step: "language", language: lang.value }).then(() => this.view && this.show(this.view, true));
    switch (v.step) {
      case "consent": {
        this.form(() => {
          const ok = (this.app.querySelector("input[name=agree]") as HTMLInputElement).checked;
          return ok ? { step: "consent", agree: true } : this.s("agree_needed");
        });
        const confirm = this.app.querySelector<HTMLElement>(".confirm")!;
        const form = this.app.querySelector<HTMLElement>("form")!;
        this.app.querySelector<HTMLButtonElement>("#disagree")!.onclick = () => { confirm.classList.remove("hidden"); form.classList.add("hidden"); };
        this.app.querySelector<HTMLButtonElement>("#disagree-back")!.onclick = () => { confirm.classList.add("hidden"); form.classList.remove("hidden"); };
        this.app.querySelector<HTMLButtonElement>("#disagree-yes")!.onclick = async () => {
          const e = await this.answer({ step: "consent", agree: false });
          if (e) (this.app.querySelector(".error") as HTMLElement).textContent = e;
        };
        break;
      }
      case "demographics": {
        this.app.querySelectorAll<HTMLInputElement>("input[data-pnts]").forEach((box) => {
          const input = this.app.querySelector<HTMLInputElement>(`input[name="${box.dataset.pnts}"]`)!;
          box.onchange = () => { input.disabled = box.checked; if (box.checked) input.value = ""; };
        });
        this.form(() => {
          const out: QuestionnaireAnswer = { step: "demographics" };
          for (const q of v.questions ?? []) {
            const box = this.app.querySelector<HTMLInputElement>(`input[data-pnts="${q.id}"]`);
            const el = this.app.querySelector<HTMLInputElement>(`[name="${q.id}"]`)!;
            let value: string | number | null = el.value.trim();
            if (box?.checked) value = PNTS;
            else if (value === "") value = null;
            else if (q.type === "number") value = Number(value);
            if (value === null && q.required) {
              el.focus();
              return `${this.s("required_note")} (${q.label})`;
            }
            if (value !== null) out[q.id] = value;
          }
          return out;
        });
        break;
      }
      case "instructions":
        this.form(() => ({ step: "instructions" }));
        break;
      case "controls":
        this.controls();
        break;
      case "lobby": {
        if (this.poll === null) this.poll = window.setInterval(() => void this.refresh(), 1000);
        const ask = this.app.querySelector<HTMLButtonElement>("#notify");
        if (ask) ask.onclick = () => void Notification.requestPermission().then(() => v && this.show(this.view ?? v, true));
        break;
      }
      case "debrief":
        this.form(() => ({ step: "debrief", comments: (this.app.querySelector("textarea") as HTMLTextAreaElement).value || null }));
        break;
      case "done": {
        const copy = this.app.querySelector<HTMLButtonElement>(".copy");
        if (copy) copy.onclick = () => void navigator.clipboard?.writeText(v.completion_code ?? "").then(() => (copy.textContent = this.s("copied")));
        if (v.redirect) setTimeout(() => { if (this.current === "done" && !this.dormant) location.href = v.redirect!; }, 5000);
        break;
      }
    }
  }

  /** The controls check: the four movement keys by position (what the game reads), named
   * as this keyboard names them, and the mouse. */
  private controls(): void {
    const seen = new Set<MoveCode>();
    let mouse = false;
    const button = this.app.querySelector<HTMLButtonElement>("form button")!;
    const update = () => {
      this.app.querySelectorAll<HTMLElement>("kbd[data-code]").forEach((k) => {
        const c = k.dataset.code as MoveCode;
        k.textContent = keyLabel(c);
        k.classList.toggle("ok", seen.has(c));
      });
      (this.app.querySelector(".controls-text") as HTMLElement).textContent = fillKeys(this.s("controls_text"));
      this.app.querySelector(".controls-layout")?.classList.toggle("hidden", !notQwerty());
      this.app.querySelector(".mouse-seen")!.classList.toggle("ok", mouse);
      button.disabled = !(seen.size === 4 && mouse);
    };
    if (this.keyListener) window.removeEventListener("keydown", this.keyListener);
    this.keyListener = (e: KeyboardEvent) => {
      learnKey(e);
      if ((MOVE_CODES as readonly string[]).includes(e.code)) seen.add(e.code as MoveCode);
      update();
    };
    window.addEventListener("keydown", this.keyListener);
    this.app.querySelector(".check-box")!.addEventListener("mousemove", () => { mouse = true; update(); });
    update();
    this.form(() => {
      if (this.keyListener) window.removeEventListener("keydown", this.keyListener);
      this.keyListener = null;
      return { step: "controls", keys: [...seen], mouse_moved: mouse };
    });
  }
}
