// The participant flow at /p/{token}: every step is asked of and validated by the
// server, so a reload anywhere comes back to the same step.

import { Game } from "./game";

interface FlowView {
  step: string;
  steps: string[];
  consent_text: string | null;
  seat_token: string | null;
  lobby_waited_s: number | null;
  lobby_timeout_s: number;
  outcome: string | null;
  completion_code: string | null;
  redirect: string | null;
}

const esc = (s: string) => s.replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" })[c]!);

export class Flow {
  private game: Game | null = null;
  private poll: number | null = null;
  private current: string | null = null;

  constructor(private app: HTMLElement, private token: string, private wsUrl: string) {}

  async refresh(): Promise<void> {
    const r = await fetch(`/api/participants/${this.token}`);
    const body = await r.json();
    if (!r.ok) return this.page("Something is wrong", `<p>${esc(body.error)}</p>`);
    this.show(body as FlowView);
  }

  private async answer(payload: Record<string, unknown>): Promise<string | null> {
    const r = await fetch(`/api/participants/${this.token}`, { method: "POST", headers: { "content-type": "application/json" }, body: JSON.stringify(payload) });
    const body = await r.json();
    if (!r.ok) return body.error as string;
    this.show(body as FlowView);
    return null;
  }

  private page(title: string, html: string): void {
    this.app.innerHTML = `<main class="page"><div class="progress"></div><h1>${esc(title)}</h1>${html}<p class="error"></p></main>`;
  }

  private progress(v: FlowView): void {
    const el = this.app.querySelector(".progress");
    if (el) el.textContent = `Step ${v.steps.indexOf(v.step) + 1} of ${v.steps.length}`;
  }

  private form(submit: () => Record<string, unknown> | string): void {
    const form = this.app.querySelector("form")!;
    form.onsubmit = async (e) => {
      e.preventDefault();
      const payload = submit();
      const error = typeof payload === "string" ? payload : await this.answer(payload);
      if (error) (this.app.querySelector(".error") as HTMLElement).textContent = error;
    };
  }

  private show(v: FlowView): void {
    const stepChanged = v.step !== this.current;
    this.current = v.step;
    if (this.poll !== null && v.step !== "lobby") {
      clearInterval(this.poll);
      this.poll = null;
    }
    if (this.game && v.step !== "practice" && v.step !== "trials") {
      this.game.stop();
      this.game = null;
    }
    document.body.dataset.step = v.step;
    switch (v.step) {
      case "consent":
        this.page("Consent", `<p>${esc(v.consent_text ?? "")}</p>
          <form><label><input type="checkbox" name="agree"> I have read this and agree to take part.</label>
          <p><button type="submit">Continue</button></p></form>`);
        this.form(() => {
          const ok = (this.app.querySelector("input[name=agree]") as HTMLInputElement).checked;
          return ok ? { step: "consent", agree: true } : "Please tick the box to agree, or close this page.";
        });
        break;
      case "demographics": {
        const sel = (name: string, opts: string[]) =>
          `<select name="${name}" required><option value="">—</option>${opts.map((o) => `<option>${o}</option>`).join("")}</select>`;
        this.page("About you", `<form class="fields">
          <label>Age <input type="number" name="age" min="18" max="100" required></label>
          <label>Gender ${sel("gender", ["female", "male", "non-binary", "other", "prefer not to say"])}</label>
          <label>Handedness ${sel("handedness", ["left", "right", "ambidextrous"])}</label>
          <label>How often do you play video games? ${sel("gaming", ["never", "less than monthly", "monthly", "weekly", "daily"])}</label>
          <p><button type="submit">Continue</button></p></form>`);
        this.form(() => {
          const f = (n: string) => (this.app.querySelector(`[name=${n}]`) as HTMLInputElement).value;
          return { step: "demographics", age: Number(f("age")), gender: f("gender"), handedness: f("handedness"), gaming: f("gaming") };
        });
        break;
      }
      case "instructions":
        this.page("How to play", `<p>You will stand in a walled field, in first person. Your task: herd the cows into the
          <b>red zone</b> in the middle. Cows move away from you when you come within about 10 m; walk behind a cow to push it towards the zone.</p>
          <ul><li><b>W A S D</b> move you forward, left, back and right (5 m/s).</li>
          <li>Click the view, then <b>move the mouse</b> to turn.</li>
          <li>First a short practice alone, then trials with a partner (a person or an artificial herder, a red figure).</li></ul>
          <form><button type="submit">I understand</button></form>`);
        this.form(() => ({ step: "instructions" }));
        break;
      case "controls": {
        this.page("Controls check", `<p>Press each of <b>W</b>, <b>A</b>, <b>S</b> and <b>D</b>, and move the mouse over this box.</p>
          <div class="check-box">move the mouse here</div><p class="keys-seen"></p>
          <form><button type="submit" disabled>Continue</button></form>`);
        const seen = new Set<string>();
        let mouse = false;
        const button = this.app.querySelector("button")!;
        const update = () => {
          (this.app.querySelector(".keys-seen") as HTMLElement).textContent =
            ["w", "a", "s", "d"].map((k) => (seen.has(k) ? `${k.toUpperCase()} ✓` : k.toUpperCase())).join("  ") + (mouse ? "   mouse ✓" : "   mouse");
          button.disabled = !(seen.size === 4 && mouse);
        };
        const onKey = (e: KeyboardEvent) => {
          const k = e.key.toLowerCase();
          if (["w", "a", "s", "d"].includes(k)) seen.add(k);
          update();
        };
        window.addEventListener("keydown", onKey);
        this.app.querySelector(".check-box")!.addEventListener("mousemove", () => { mouse = true; update(); });
        update();
        this.form(() => {
          window.removeEventListener("keydown", onKey);
          return { step: "controls", keys: [...seen], mouse_moved: mouse };
        });
        break;
      }
      case "practice":
      case "trials":
        if (!this.game || stepChanged) {
          this.game?.stop();
          this.game = new Game(this.app, this.wsUrl, v.seat_token!);
          this.game.onFinished = () => setTimeout(() => void this.refresh(), 1500);
          this.game.start();
        }
        break;
      case "lobby": {
        const left = Math.max(0, v.lobby_timeout_s - (v.lobby_waited_s ?? 0));
        this.page("Finding you a partner", `<p>Please wait while we pair you with another participant.</p>
          <p class="lobby-wait">Up to ${Math.ceil(left)} s more.</p>`);
        if (this.poll === null) this.poll = window.setInterval(() => void this.refresh(), 1000);
        break;
      }
      case "debrief":
        this.page("Thank you", `<p>${v.outcome === "completed" ? "You finished all the trials." : v.outcome === "no_partner" ? "We could not find you a partner in time." : "The session ended early (a connection was lost)."}
          The study looks at how people choose which cow to herd next, and how artificial partners can herd like people.</p>
          <form><label>Anything you would like to tell us? <textarea name="comments" rows="3"></textarea></label>
          <p><button type="submit">Finish</button></p></form>`);
        this.form(() => ({ step: "debrief", comments: (this.app.querySelector("textarea") as HTMLTextAreaElement).value || null }));
        break;
      case "done":
        this.page("All done", `<p>Your completion code:</p><p class="code">${esc(v.completion_code ?? "")}</p>
          ${v.redirect ? `<p>Taking you back… <a href="${esc(v.redirect)}">continue</a></p>` : "<p>You can close this page.</p>"}`);
        if (v.redirect) setTimeout(() => (location.href = v.redirect!), 3000);
        break;
    }
    this.progress(v);
  }
}
