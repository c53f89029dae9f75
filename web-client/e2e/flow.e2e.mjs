// Walk-throughs of the participant flow a lab pilots (issue 13), in headless Debian
// Chromium against a real `corral serve` and a real SQLite file: a study with its own
// texts and an extra question (and the admin's preview of it); a participant who does not
// agree; a lobby that times out; a participant who comes back by the back button, by a
// second click of the link and in a second tab (one record); AZERTY keys; broken and
// refused links. Screenshots (flow-*.png) go to e2e/screenshots/, or with
// E2E_DOCS_SCREENSHOTS=1 to docs/screenshots/ (the ones the docs show).

import { spawn, spawnSync } from "node:child_process";
import { mkdtempSync, mkdirSync } from "node:fs";
import { tmpdir } from "node:os";
import path from "node:path";
import assert from "node:assert/strict";
import { DOCS, FULL_VIEWPORT, SMALL_VIEWPORT, launchChromium, paceFrames } from "./pages.mjs";

const here = path.dirname(new URL(import.meta.url).pathname);
const bin = path.resolve(here, "../../target/release/corral");
const shots = process.env.E2E_DOCS_SCREENSHOTS ? path.resolve(here, "../../docs/screenshots") : path.join(here, "screenshots");
mkdirSync(shots, { recursive: true });
const shot = (page, name, opts = {}) => page.screenshot({ path: path.join(shots, `flow-${name}.png`), ...opts });
const db = path.join(mkdtempSync(path.join(tmpdir(), "corral-flow-e2e-")), "corral.db");

function sql(query, ...args) {
  const py = "import sqlite3, sys, json; c = sqlite3.connect(sys.argv[1]); print(json.dumps(c.execute(sys.argv[2], json.loads(sys.argv[3])).fetchall()))";
  const r = spawnSync("python3", ["-c", py, db, query, JSON.stringify(args)], { encoding: "utf8" });
  if (r.status !== 0) throw new Error(r.stderr);
  return JSON.parse(r.stdout);
}

const made = spawnSync(bin, ["admin", "create-user", "lab", "--db", db], { input: "correct horse battery\n", encoding: "utf8" });
assert.equal(made.status, 0, made.stderr);
const server = spawn(bin, ["serve", "--addr", "127.0.0.1:0", "--db", db, "--no-demo", "--grace", "2", "--web", path.resolve(here, "../dist")], { stdio: ["ignore", "pipe", "inherit"] });
const base = await new Promise((resolve, reject) => {
  server.stdout.on("data", (d) => {
    const m = /http:\/\/([0-9.:]+)/.exec(String(d));
    if (m) resolve(`http://${m[1]}`);
  });
  server.on("exit", (c) => reject(new Error(`server exited ${c}`)));
});

const browser = await launchChromium();
let failed = false;
async function test(name, fn) {
  const t0 = Date.now();
  try {
    await fn();
    console.log(`ok   ${name} (${((Date.now() - t0) / 1000).toFixed(1)} s)`);
  } catch (e) {
    failed = true;
    console.log(`FAIL ${name}: ${e.stack || e}`);
  }
}
// Pages at 20 fps in 480x270 (e2e/pages.mjs); the pilot participant's page (where the
// HUD's place in the view is checked) is 1280x720, and every page draws at the browser's
// own rate in 1280x720 when the docs' screenshots are taken.
const FULL = FULL_VIEWPORT;
const newContext = async (opts = {}) => {
  const ctx = await browser.newContext({ viewport: DOCS ? FULL : SMALL_VIEWPORT, ...opts });
  await paceFrames(ctx, DOCS ? 0 : 20);
  return ctx;
};
const newPage = async (opts) => (await newContext(opts)).newPage();
const state = (page) => page.evaluate(() => window.__corral && JSON.parse(JSON.stringify(window.__corral)));
async function waitFor(page, pred, what, ms = 20000) {
  const t0 = Date.now();
  for (;;) {
    const s = await state(page);
    if (s && pred(s)) return s;
    if (Date.now() - t0 > ms) throw new Error(`timed out waiting for ${what}: ${JSON.stringify(s && { phase: s.phase, tick: s.tick })}`);
    await page.waitForTimeout(50);
  }
}
const step = (page) => page.evaluate(() => document.body.dataset.step);
async function untilStep(page, want, ms = 30000) {
  await page.waitForFunction((w) => document.body.dataset.step === w, want, { timeout: ms });
}

/** Logged in as `lab`. */
async function adminPage() {
  const page = await newPage();
  page.on("console", (m) => { if (m.type() === "error") console.log("admin console:", m.text()); });
  page.on("pageerror", (e) => console.log("admin page error:", e.message));
  await page.goto(`${base}/admin`);
  await page.fill("input[name=name]", "lab");
  await page.fill("input[name=password]", "correct horse battery");
  await page.getByRole("button", { name: "Log in" }).click();
  await page.getByText("Live rooms").waitFor();
  return page;
}

/** Creates a study from a TOML file in the admin app; returns its id and link. */
async function createStudy(admin, toml, name) {
  await admin.locator("summary", { hasText: "or from a study file" }).click();
  await admin.fill("#study-toml", toml);
  await admin.getByRole("button", { name: "Create study from this file" }).click();
  const study = admin.locator(".study", { hasText: name });
  await Promise.race([study.waitFor(), admin.locator("#study-error:not(:empty)").waitFor().then(async () => {
    throw new Error(`study refused: ${await admin.locator("#study-error").textContent()}`);
  })]);
  const id = Number(await study.getAttribute("data-study"));
  await admin.locator("summary", { hasText: "or from a study file" }).click(); // close it again
  return { id, link: `${base}/join?study=${id}`, locator: study };
}

const blocks = (practiceS, paired, moreSolo = false) => `
[[blocks]]
name = "practice"
kind = "practice"
mode = "solo"
conditions = "iniExperimentA"
trials = "1"
time_limit_s = ${practiceS}
${moreSolo ? `
[[blocks]]
name = "more practice"
kind = "practice"
mode = "solo"
conditions = "iniExperimentA"
trials = "2"
time_limit_s = 0.5
` : ""}${paired ? `
[[blocks]]
name = "test"
kind = "test"
mode = "paired"
conditions = "${paired}"
trials = "7"
time_limit_s = 0.5
` : ""}`;

const PILOT = `name = "Pilot with custom texts"
seed = 5
partner = "aa"
countdown_s = 2
inter_trial_s = 0.5
minutes = 12
contact = "Dr Ada Herd, herding-lab@uni.example"
redirect = "${base}/thanks?cc={code}"
completion_codes = { completed = "PILOT-OK", declined = "PILOT-NOCONSENT", no_partner = "PILOT-NP", interrupted = "PILOT-INT" }

[consent_details]
title = "How people herd together"
lab = "Herding Lab, University of Example"
ethics = "Approved by the Human Research Ethics Committee, ref. 2026/123"

[texts]
consent = """
## Herding pilot

We are piloting a **herding game** at the Herding Lab. You will play on your own, then with a computer partner, about {minutes} minutes.

- We record your moves in the game and your answers.
- You can stop at any time.

<script>alert("not run")</script>
"""
instructions = """
Bring the cows into the **red zone**, as quickly as you can. Use **{keys}** to walk, and the mouse to look around.
"""
debrief = """
Thanks for piloting our game! Tell us what was confusing below.
"""

[[questions]]
id = "sleep"
type = "choice"
label = "How well did you sleep last night?"
options = ["badly", "so-so", "well"]
prefer_not_to_say = true

[[aa_conditions]]
name = "sca"
policy = "sca"
${blocks(4, "iniExperimentC-HumanAA-HumanPlayer{player}", true)}`;

const PAIRS = `name = "Pairs with a short lobby"
seed = 6
partner = "human"
lobby_timeout_s = 3
lobby_fallback = "end"
countdown_s = 0
inter_trial_s = 0.5
contact = "Dr Ada Herd, herding-lab@uni.example"
completion_codes = { completed = "PAIRS-OK", no_partner = "PAIRS-TIMEOUT", interrupted = "PAIRS-INT" }
${blocks(0.5, "iniExperimentC")}`;

const TEAMS = `name = "Teams"
seed = 8
partner = "human"
lobby_timeout_s = 60
lobby_fallback = "end"
countdown_s = 0
inter_trial_s = 0.5
contact = "Dr Ada Herd, herding-lab@uni.example"
completion_codes = { completed = "TEAMS-OK", no_partner = "TEAMS-TIMEOUT", partner_lost = "TEAMS-PARTNER", interrupted = "TEAMS-INT" }

[[blocks]]
name = "practice"
kind = "practice"
mode = "solo"
conditions = "iniExperimentA"
trials = "1"
time_limit_s = 0.5

[[blocks]]
name = "test"
kind = "test"
mode = "paired"
conditions = "iniExperimentC"
trials = "7"
time_limit_s = 60
`;

const keys = ["consent", "questions", "instructions", "lobby", "break", "debrief", "declined", "completed", "no_partner", "partner_lost", "disconnected", "interrupted"];
const BILINGUAL = `name = "Bilingual"
seed = 9
languages = ["en", "fr"]
default_questions = false
completion_codes = { completed = "BI-OK" }

[texts]
${keys.map((k) => k === "consent"
    ? `consent = { en = "**Welcome.** You will herd cows.", fr = "**Bienvenue.** Vous allez rassembler des vaches." }`
    : `${k} = { en = "English ${k}", fr = "Français ${k}" }`).join("\n")}

[strings]
consent_title = { en = "Consent", fr = "Consentement" }
continue = { en = "Continue", fr = "Continuer" }
agree_label = { en = "I agree to take part.", fr = "J'accepte de participer." }
disagree = { en = "I do not agree", fr = "Je refuse" }
language = { en = "Language", fr = "Langue" }
progress = { en = "Step {n} of {total}", fr = "Étape {n} sur {total}" }

[[questions]]
id = "age"
type = "number"
label = { en = "Age", fr = "Âge" }
min = 18
max = 100
prefer_not_to_say = true
${blocks(120, null)}`;

const SOLO = `name = "Solo with a long practice"
seed = 7
countdown_s = 1
inter_trial_s = 0.5
completion_codes = { completed = "SOLO-OK" }
${blocks(120, null)}`;

/** The questionnaire: the thesis' four questions, and `extra` (name -> value). */
async function answerQuestions(p, extra = {}) {
  await untilStep(p, "demographics");
  await p.fill("input[name=age]", "29");
  await p.selectOption("select[name=gender]", "female");
  await p.selectOption("select[name=handedness]", "right");
  await p.selectOption("select[name=gaming]", "weekly");
  for (const [k, v] of Object.entries(extra)) await p.selectOption(`select[name=${k}]`, v);
}

/** The controls check by key position (what the game reads). */
async function passControls(p, keys = { KeyW: "w", KeyA: "a", KeyS: "s", KeyD: "d" }) {
  await untilStep(p, "controls");
  for (const [code, key] of Object.entries(keys)) {
    await p.evaluate(([c, k]) => window.dispatchEvent(new KeyboardEvent("keydown", { code: c, key: k })), [code, key]);
  }
  await p.hover(".check-box");
  await p.mouse.move(600, 420);
}

let admin;
let pilot, pairs, solo, teams;

await test("a study with its own texts and an extra question: admin preview, then a participant from Prolific", async () => {
  admin = await adminPage();
  pilot = await createStudy(admin, PILOT, "Pilot with custom texts");
  pairs = await createStudy(admin, PAIRS, "Pairs with a short lobby");
  solo = await createStudy(admin, SOLO, "Solo with a long practice");
  teams = await createStudy(admin, TEAMS, "Teams");
  await createStudy(admin, BILINGUAL, "Bilingual");
  // The admin previews every page of the study.
  await pilot.locator.locator("summary", { hasText: "Preview every page" }).click();
  const tabs = pilot.locator.locator(".preview-tabs button");
  await tabs.first().waitFor();
  const names = await tabs.allTextContents();
  for (const n of ["consent", "demographics", "instructions", "controls", "lobby", "break", "debrief (completed)", "debrief (interrupted)", "done (completed)", "done (declined)"]) {
    assert.ok(names.includes(n), `preview has ${n}: ${names}`);
  }
  await pilot.locator.locator(".preview-frame").getByText("Herding pilot").waitFor();
  await pilot.locator.scrollIntoViewIfNeeded();
  await shot(admin, "admin-preview-consent", { fullPage: false });
  await tabs.filter({ hasText: "demographics" }).click();
  await pilot.locator.locator(".preview-frame").getByText("How well did you sleep last night?").waitFor();
  await tabs.filter({ hasText: "done (declined)" }).click();
  await pilot.locator.locator(".preview-frame").getByText("PILOT-NOCONSENT").waitFor();
  // A participant from Prolific.
  const p = await newPage({ viewport: FULL });
  await p.goto(`${pilot.link}&PROLIFIC_PID=PILOT1&STUDY_ID=pro&SESSION_ID=s1`);
  await untilStep(p, "consent");
  await p.getByRole("heading", { name: "Herding pilot" }).waitFor();
  const consent = await p.locator(".text").innerHTML();
  assert.ok(consent.includes("<strong>herding game</strong>") && consent.includes("about 12 minutes"), consent);
  assert.ok(!consent.includes("<script") && consent.includes("&lt;script&gt;"), "raw HTML is shown as text, never run");
  assert.ok((await p.locator(".contact").textContent()).includes("herding-lab@uni.example"));
  // The study's facts above the text, the contact last.
  const facts = await p.locator("dl.facts").evaluate((dl) => [...dl.querySelectorAll("dt")].map((dt) => `${dt.textContent}: ${dt.nextElementSibling.textContent}`));
  assert.deepEqual(facts, ["Study: How people herd together", "Researchers: Herding Lab, University of Example",
    "Ethics approval: Approved by the Human Research Ethics Committee, ref. 2026/123", "Contact: Dr Ada Herd, herding-lab@uni.example"]);
  await shot(p, "custom-consent", { fullPage: true });
  await p.check("input[name=agree]");
  await p.getByRole("button", { name: "Continue" }).click();
  await answerQuestions(p);
  // The extra question is required: refused until answered.
  await p.getByRole("button", { name: "Continue" }).click();
  await p.locator(".error", { hasText: "How well did you sleep" }).waitFor();
  assert.equal(await step(p), "demographics");
  await p.selectOption("select[name=sleep]", "prefer not to say");
  await shot(p, "custom-questions", { fullPage: true });
  await p.getByRole("button", { name: "Continue" }).click();
  await untilStep(p, "instructions");
  assert.ok((await p.locator(".text").textContent()).includes("Use W A S D to walk"));
  // Its blocks: two practice trials (one per block) and one paired, the longest 4 s; the picture.
  assert.equal(await p.locator(".plan").textContent(), "You will play 3 trials. Each ends when every cow is in the red zone, or after 4 s at most.");
  await p.locator(".picture-label.cows").waitFor();
  await shot(p, "instructions-picture", { fullPage: true });
  await p.getByRole("button", { name: "I understand" }).click();
  await passControls(p);
  await p.getByRole("button", { name: "Continue" }).click();
  // Practice: the HUD says the time left and the cows in the zone; the countdown sits
  // above the centre.
  await waitFor(p, (s) => s.phase === "countdown", "countdown");
  await p.waitForTimeout(300);
  const cd = await p.locator(".countdown").boundingBox();
  assert.ok(cd && cd.y + cd.height < FULL.height * 0.3, `countdown in the upper part of the view: ${JSON.stringify(cd)}`);
  await shot(p, "hud-countdown");
  await waitFor(p, (s) => s.phase === "running", "practice running");
  await p.waitForTimeout(400);
  const hud = await p.locator(".hud").textContent();
  assert.match(hud, /Time left 0:0[1-4]/);
  assert.match(hud, /Cows in the zone: 0 of 1/);
  await p.keyboard.press("F2");
  await p.waitForTimeout(1200);
  const debug = await p.locator(".debug").textContent();
  assert.match(debug, /frames +\d+\.\d fps, interval p95 \d+\.\d ms/);
  await shot(p, "hud-running");
  // The second solo block (a room of its own, the same step) and the paired block with
  // the artificial partner, then the debrief.
  await untilStep(p, "debrief", 40000);
  const rooms = sql("SELECT r.kind, COUNT(t.id) FROM rooms r JOIN seats s ON s.room_id = r.id JOIN participants p ON p.id = s.participant_id LEFT JOIN trials t ON t.room_id = r.id WHERE p.prolific_pid = 'PILOT1' GROUP BY r.id ORDER BY r.id");
  assert.deepEqual(rooms, [["solo", 1], ["solo", 1], ["human-aa", 1]], "each block played in the browser");
  assert.ok((await p.locator(".ending").textContent()).includes("finished all the trials"));
  assert.ok((await p.locator(".text").textContent()).includes("Thanks for piloting our game"));
  await p.fill("textarea[name=comments]", "The zone was easy to see.");
  await p.getByRole("button", { name: "Finish" }).click();
  await untilStep(p, "done");
  assert.equal(await p.locator(".code").textContent(), "PILOT-OK");
  await shot(p, "custom-done");
  // Prolific participants go back to Prolific (here: the lab's own page) with their code.
  await p.waitForURL(/\/thanks\?cc=PILOT-OK$/, { timeout: 10000 });
  const [[demo, outcome, code, comments]] = sql("SELECT demographics, outcome, completion_code, comments FROM participants WHERE prolific_pid = 'PILOT1'");
  assert.deepEqual(JSON.parse(demo), { age: 29, gender: "female", handedness: "right", gaming: "weekly", sleep: "prefer not to say" });
  assert.deepEqual([outcome, code, comments], ["completed", "PILOT-OK", "The zone was easy to see."]);
  await p.context().close();
});

await test("a study in two languages: the browser's language, and a switch on the consent page", async () => {
  const bi = await admin.locator(".study", { hasText: "Bilingual" }).getAttribute("data-study");
  const p = await newPage({ locale: "fr-FR" });
  await p.goto(`${base}/join?study=${bi}`);
  await untilStep(p, "consent");
  await p.getByRole("heading", { name: "Consentement" }).waitFor();
  assert.ok((await p.locator(".text").innerHTML()).includes("<strong>Bienvenue.</strong>"));
  assert.equal(await p.locator("html").getAttribute("lang"), "fr");
  assert.equal(await p.locator(".progress").textContent(), "Étape 1 sur 5");
  await shot(p, "french-consent");
  await p.selectOption("select[name=language]", "en");
  await p.getByRole("heading", { name: "Consent", exact: true }).waitFor();
  assert.ok((await p.locator(".text").textContent()).includes("You will herd cows."));
  await p.selectOption("select[name=language]", "fr");
  await p.getByRole("heading", { name: "Consentement" }).waitFor();
  await p.check("input[name=agree]");
  await p.getByRole("button", { name: "Continuer" }).click();
  await untilStep(p, "demographics");
  assert.ok((await p.locator(".question").textContent()).includes("Âge"));
  const [[lang]] = sql("SELECT language FROM participants WHERE corral_study = ?", Number(bi));
  assert.equal(lang, "fr");
  await p.context().close();
});

await test("a participant who does not agree: their own page and code, nothing taken", async () => {
  const p = await newPage();
  await p.goto(`${pilot.link}&PROLIFIC_PID=DECLINE1&STUDY_ID=pro&SESSION_ID=s2`);
  await untilStep(p, "consent");
  await p.getByRole("button", { name: "I do not agree" }).click();
  await p.getByText("Are you sure you do not want to take part?").waitFor();
  await shot(p, "decline-confirm");
  await p.getByRole("button", { name: "Yes, I do not want to take part" }).click();
  await untilStep(p, "done");
  await p.getByRole("heading", { name: "You are not taking part" }).waitFor();
  assert.equal(await p.locator(".code").textContent(), "PILOT-NOCONSENT");
  await shot(p, "decline-done");
  const [[outcome, consent, session]] = sql("SELECT outcome, consent_at, session_index FROM participants WHERE prolific_pid = 'DECLINE1'");
  assert.deepEqual([outcome, consent, session], ["declined", null, null]);
  await p.context().close();
});

await test("a lobby that times out: the page says so, with the timeout code", async () => {
  const p = await newPage();
  await p.goto(pairs.link);
  await untilStep(p, "consent");
  await p.check("input[name=agree]");
  await p.getByRole("button", { name: "Continue" }).click();
  await answerQuestions(p);
  await p.getByRole("button", { name: "Continue" }).click();
  await untilStep(p, "instructions");
  await p.getByRole("button", { name: "I understand" }).click();
  await passControls(p);
  await p.getByRole("button", { name: "Continue" }).click();
  await untilStep(p, "lobby", 30000);
  await p.locator(".lobby-wait").waitFor();
  await shot(p, "lobby-waiting");
  await untilStep(p, "debrief", 20000);
  assert.ok((await p.locator(".ending").textContent()).includes("could not find you a partner in time"));
  await shot(p, "lobby-timeout");
  await p.getByRole("button", { name: "Finish" }).click();
  await untilStep(p, "done");
  assert.equal(await p.locator(".code").textContent(), "PAIRS-TIMEOUT");
  // A lab-link participant is not sent anywhere: the code stays on the page.
  assert.equal(await p.locator("a.redirect").count(), 0);
  const rows = sql("SELECT outcome, completion_code FROM participants WHERE corral_study = ? AND entry = 'link'", pairs.id);
  assert.deepEqual(rows, [["no_partner", "PAIRS-TIMEOUT"]]);
  await p.context().close();
});

await test("the lobby shows its progress and, on pairing, a tab title, a chime and a notification; a partner lost for good: the one left behind is told so, with the partner-lost code", async () => {
  const arrive = async (opts) => {
    const p = await newPage(opts);
    await p.goto(teams.link);
    await untilStep(p, "consent");
    await p.check("input[name=agree]");
    await p.getByRole("button", { name: "Continue" }).click();
    await answerQuestions(p);
    await p.getByRole("button", { name: "Continue" }).click();
    await untilStep(p, "instructions");
    await p.getByRole("button", { name: "I understand" }).click();
    await passControls(p);
    await p.getByRole("button", { name: "Continue" }).click();
    return p;
  };
  // The first arrival waits: a progress bar, and (they allowed notifications) a word that
  // they will be notified. Then they look at another tab.
  const a = await arrive({ permissions: ["notifications"] });
  await untilStep(a, "lobby");
  await a.locator(".lobby-progress progress").waitFor();
  assert.ok((await a.locator(".lobby-notify").textContent()).includes("You will be notified"));
  await shot(a, "lobby-progress");
  const title = await a.title();
  const seen = (hidden) => a.evaluate((h) => {
    Object.defineProperty(document, "hidden", { configurable: true, get: () => h });
    Object.defineProperty(document, "visibilityState", { configurable: true, get: () => (h ? "hidden" : "visible") });
    document.dispatchEvent(new Event("visibilitychange"));
  }, hidden);
  await seen(true);
  const b = await arrive();
  const paired = await (await a.waitForFunction(() => window.__corralPaired, null, { timeout: 40000 })).jsonValue();
  assert.deepEqual([paired.title, paired.chimed, paired.notified], ["Your partner is here!", true, true], JSON.stringify(paired));
  assert.equal(await a.title(), "Your partner is here!");
  await seen(false);
  assert.equal(await a.title(), title, "the title comes back when the tab is looked at");
  for (const p of [a, b]) await waitFor(p, (s) => s.phase === "running" && s.others.length === 1, "paired trial", 40000);
  const partnerText = await a.locator(".hud-partner").textContent();
  assert.ok(partnerText.includes("Partner: connected"), partnerText);
  await b.context().close(); // b's browser goes away for good
  await waitFor(a, (s) => s.phase === "paused", "paused", 10000);
  await a.locator(".overlay", { hasText: "your partner lost their connection" }).waitFor();
  await untilStep(a, "debrief", 20000);
  assert.ok((await a.locator(".ending").textContent()).includes("Your partner lost their connection and did not come back"));
  await shot(a, "partner-lost");
  await a.getByRole("button", { name: "Finish" }).click();
  await untilStep(a, "done");
  assert.equal(await a.locator(".code").textContent(), "TEAMS-PARTNER");
  const rows = sql("SELECT outcome, completion_code FROM participants WHERE corral_study = ? ORDER BY id", teams.id);
  assert.deepEqual(rows.map((r) => r[0]).sort(), ["disconnected", "partner_lost"], `both endings recorded (the one who left never came back): ${JSON.stringify(rows)}`);
  await a.context().close();
});

await test("coming back: the back button, a second click of the link, a second tab — one record", async () => {
  const ctx = await newContext();
  const p = await ctx.newPage();
  await p.goto(`${base}/`);
  await p.evaluate((l) => (location.href = l), pilot.link.replace(base, ""));
  await untilStep(p, "consent");
  const first = p.url();
  await p.check("input[name=agree]");
  await p.getByRole("button", { name: "Continue" }).click();
  await untilStep(p, "demographics");
  // Back to the page with the link, then forward again: the same step.
  await p.goBack();
  await p.waitForURL(`${base}/`);
  await p.goForward();
  await untilStep(p, "demographics");
  assert.equal(p.url(), first);
  // Back, and the link clicked again: the same record, at the same step.
  await p.goBack();
  await p.waitForURL(`${base}/`);
  await p.evaluate((l) => (location.href = l), pilot.link.replace(base, ""));
  await untilStep(p, "demographics");
  assert.equal(p.url(), first, "the second click comes back to the same personal link");
  await shot(p, "returning");
  // The link opened in a second tab: that tab carries on, the first one says so plainly.
  const second = await ctx.newPage();
  await second.goto(pilot.link);
  await untilStep(second, "demographics");
  assert.equal(second.url(), first);
  await untilStep(p, "elsewhere", 5000);
  await p.getByText("The study is open in another tab").waitFor();
  await shot(p, "second-tab");
  // The second tab goes on; the first takes over again when asked to.
  await answerQuestions(second, { sleep: "well" });
  await second.getByRole("button", { name: "Continue" }).click();
  await untilStep(second, "instructions");
  await p.getByRole("button", { name: "Continue in this tab instead" }).click();
  await untilStep(p, "instructions");
  await untilStep(second, "elsewhere", 5000);
  // The tab in charge is closed: the one that stepped back takes over by itself.
  await p.close();
  await untilStep(second, "instructions", 10000);
  const links = sql("SELECT COUNT(*) FROM participants WHERE corral_study = ? AND entry = 'link'", pilot.id);
  assert.deepEqual(links, [[1]], "one record for the returning participant");
  await ctx.close();
});

await test("a stale tab that answers a step already done is shown the current step in plain words", async () => {
  const ctx = await newContext();
  const a = await ctx.newPage();
  await a.goto(pilot.link);
  await untilStep(a, "consent");
  // A second browser window that BroadcastChannel cannot reach (another context shares
  // nothing): same record by its personal link.
  const url = a.url();
  const other = await newPage();
  await other.goto(url);
  await untilStep(other, "consent");
  await other.check("input[name=agree]");
  await other.getByRole("button", { name: "Continue" }).click();
  await untilStep(other, "demographics");
  await a.check("input[name=agree]");
  await a.getByRole("button", { name: "Continue" }).click();
  await untilStep(a, "demographics");
  const notice = await a.locator(".notice").textContent();
  assert.ok(notice.includes("This page was out of date"), notice);
  assert.ok(!(await a.locator("main").textContent()).includes("not the current step"), "no developer text");
  await shot(a, "stale-tab");
  await other.context().close();
  await ctx.close();
});

await test("AZERTY: the check names Z Q S D, reads positions, and W's place moves the herder", async () => {
  const ctx = await newContext();
  await ctx.addInitScript(() => {
    const azerty = new Map([["KeyW", "z"], ["KeyA", "q"], ["KeyS", "s"], ["KeyD", "d"], ["KeyQ", "a"], ["KeyZ", "w"]]);
    Object.defineProperty(navigator, "keyboard", { value: { getLayoutMap: async () => azerty }, configurable: true });
  });
  const p = await ctx.newPage();
  await p.goto(solo.link);
  await untilStep(p, "consent");
  await p.check("input[name=agree]");
  await p.getByRole("button", { name: "Continue" }).click();
  await answerQuestions(p);
  await p.getByRole("button", { name: "Continue" }).click();
  await untilStep(p, "instructions");
  assert.ok((await p.locator(".text").textContent()).includes("Z Q S D"), "the instructions name this keyboard's keys");
  await p.getByRole("button", { name: "I understand" }).click();
  await untilStep(p, "controls");
  assert.equal(await p.locator(".keys kbd").allTextContents().then((t) => t.join(" ")), "Z Q S D");
  await p.locator(".controls-layout:not(.hidden)").waitFor();
  // Letters are not positions: an AZERTY "w" (where QWERTY has Z) does not count for W's place.
  await p.evaluate(() => window.dispatchEvent(new KeyboardEvent("keydown", { code: "KeyZ", key: "w" })));
  await passControls(p, { KeyW: "z", KeyA: "q", KeyS: "s", KeyD: "d" });
  await shot(p, "controls-azerty");
  await p.getByRole("button", { name: "Continue" }).click();
  const s0 = await waitFor(p, (s) => s.phase === "running" && s.own, "practice running", 30000);
  assert.ok((await p.locator(".hud-hint").textContent()).includes("Z Q S D"));
  await p.evaluate(() => window.dispatchEvent(new KeyboardEvent("keydown", { code: "KeyW", key: "z" })));
  await p.waitForTimeout(1000);
  await p.evaluate(() => window.dispatchEvent(new KeyboardEvent("keyup", { code: "KeyW", key: "z" })));
  const s1 = await state(p);
  const moved = Math.hypot(s1.own.x - s0.own.x, s1.own.y - s0.own.y);
  assert.ok(moved > 3, `Z (W's place) moved the herder ${moved} m`);
  const [[keys]] = sql("SELECT controls_ok_at IS NOT NULL FROM participants WHERE corral_study = ?", solo.id);
  assert.equal(keys, 1);
  await ctx.close();
});

await test("broken and refused links get a page that says what happened, what to do and whom to contact", async () => {
  const p = await newPage();
  // A participant link cut short: not the demo page.
  await p.goto(`${base}/p/3f9c2a`);
  await p.getByRole("heading", { name: "This link does not work" }).waitFor();
  assert.equal(await p.getByText("Play with an artificial partner").count(), 0, "not the public landing page");
  await shot(p, "broken-link");
  // A whole-looking link nobody has.
  await p.goto(`${base}/p/0123456789abcdef0123456789abcdef`);
  await p.getByRole("heading", { name: "This link does not work" }).waitFor();
  // A slot link with a typo: an HTML page, not JSON.
  const r = await p.goto(`${base}/join?slot=nope`);
  assert.equal(r.status(), 404);
  assert.ok(r.headers()["content-type"].startsWith("text/html"));
  await p.getByRole("heading", { name: "This link does not work" }).waitFor();
  // A full slot: the study's contact on the page.
  await admin.bringToFront();
  await pairs.locator.locator("input.cap").fill("1");
  await pairs.locator.getByRole("button", { name: "Schedule a slot (now)" }).click();
  const slotLink = await pairs.locator.locator("code.slot-link").first().textContent();
  const taker = await newPage();
  await taker.goto(slotLink);
  await untilStep(taker, "consent");
  await taker.check("input[name=agree]");
  await taker.getByRole("button", { name: "Continue" }).click();
  await untilStep(taker, "demographics");
  const full = await p.goto(slotLink);
  assert.equal(full.status(), 403);
  await p.getByRole("heading", { name: "This session is full" }).waitFor();
  assert.ok((await p.textContent("body")).includes("herding-lab@uni.example"), "the study's contact");
  assert.ok(!(await p.textContent("body")).includes("{\""), "no JSON");
  await shot(p, "slot-full");
  await taker.context().close();
  await p.context().close();
});

await test("admin: participants with their ending, code, room and condition; links with copy buttons; dates with time zones", async () => {
  await admin.reload();
  await admin.getByText("Live rooms").waitFor();
  const table = admin.locator("table.participants");
  await table.waitFor();
  const row = table.locator("tr", { hasText: "PILOT1" });
  const text = await row.textContent();
  assert.ok(text.includes("completed") && text.includes("PILOT-OK") && text.includes("session 0") && text.includes("sca") && text.includes("sleep: prefer not to say"), text);
  assert.ok(/\d/.test(await row.locator("td").nth(11).textContent()), "the room");
  assert.ok((await table.locator("tr", { hasText: "DECLINE1" }).textContent()).includes("declined"));
  assert.ok(await admin.locator("button.copy-link").count() >= 3);
  const slotText = await pairs.locator.locator("p", { hasText: "Slots:" }).textContent();
  assert.match(slotText, /\d{4}.*\d{1,2}:\d{2}.*(UTC|GMT|[A-Z]{2,5}|[+-]\d)/, slotText);
  assert.ok(await admin.locator("#live").isHidden(), "no empty live view");
  await admin.locator("#participants").scrollIntoViewIfNeeded();
  await shot(admin, "admin-participants", { fullPage: true });
});

await browser.close();
server.kill("SIGTERM");
process.exit(failed ? 1 : 0);
