// End-to-end tests in headless Debian Chromium (playwright-core, /usr/bin/chromium)
// against a real `corral serve` with a real SQLite file. Screenshots go to
// e2e/screenshots/, or with E2E_DOCS_SCREENSHOTS=1 to docs/screenshots/ (the ones the
// docs show). Run from web-client/ after `npm run build` and a release build of the
// server: `npm run e2e`.

import { spawn, spawnSync } from "node:child_process";
import { mkdtempSync, mkdirSync, readFileSync, rmSync } from "node:fs";
import { tmpdir } from "node:os";
import path from "node:path";
import assert from "node:assert/strict";
import { DOCS, FULL_VIEWPORT, SMALL_VIEWPORT, launchChromium, paceFrames } from "./pages.mjs";

const here = path.dirname(new URL(import.meta.url).pathname);
const bin = path.resolve(here, "../../target/release/corral");
const shots = process.env.E2E_DOCS_SCREENSHOTS ? path.resolve(here, "../../docs/screenshots") : path.join(here, "screenshots");
mkdirSync(shots, { recursive: true });
const db = path.join(mkdtempSync(path.join(tmpdir(), "corral-e2e-")), "corral.db");

function sql(query, ...args) {
  const py = "import sqlite3, sys, json; c = sqlite3.connect(sys.argv[1]); print(json.dumps(c.execute(sys.argv[2], json.loads(sys.argv[3])).fetchall()))";
  const r = spawnSync("python3", ["-c", py, db, query, JSON.stringify(args)], { encoding: "utf8" });
  if (r.status !== 0) throw new Error(r.stderr);
  return JSON.parse(r.stdout);
}

/** The logged ticks ({trial_id, tick, herders, targets}), read through `corral export
 * --format jsonl` (the store is the one reader of the tick log's compact chunks). */
function loggedTicks() {
  const out = mkdtempSync(path.join(tmpdir(), "corral-e2e-ticks-"));
  const r = spawnSync(bin, ["export", "--db", db, "--format", "jsonl", "--out", out], { encoding: "utf8" });
  if (r.status !== 0) throw new Error(r.stderr);
  const rows = readFileSync(path.join(out, "ticks.jsonl"), "utf8").split("\n").filter(Boolean).map((l) => JSON.parse(l));
  rmSync(out, { recursive: true, force: true });
  return rows;
}

const server = spawn(bin, ["serve", "--addr", "127.0.0.1:0", "--db", db, "--no-demo", "--custom-rooms", "--web", path.resolve(here, "../dist")], { stdio: ["ignore", "pipe", "inherit"] });
const base = await new Promise((resolve, reject) => {
  server.stdout.on("data", (d) => {
    const m = /http:\/\/([0-9.:]+)/.exec(String(d));
    if (m) resolve(`http://${m[1]}`);
  });
  server.on("exit", (c) => reject(new Error(`server exited ${c}`)));
});

async function openRoom(req) {
  const r = await fetch(`${base}/api/rooms`, { method: "POST", headers: { "content-type": "application/json" }, body: JSON.stringify(req) });
  const body = await r.json();
  assert.equal(r.status, 201, JSON.stringify(body));
  return body;
}
const tokenOf = (room, h) => room.seats[h].token;
const state = (page) => page.evaluate(() => window.__corral && JSON.parse(JSON.stringify(window.__corral)));
async function waitFor(page, pred, what, ms = 20000) {
  const t0 = Date.now();
  for (;;) {
    const s = await state(page);
    if (s && pred(s)) return s;
    if (Date.now() - t0 > ms) throw new Error(`timed out waiting for ${what}: ${JSON.stringify(s && { phase: s.phase, tick: s.tick, own: s.own, targets: s.targets })}`);
    await page.waitForTimeout(50);
  }
}

const browser = await launchChromium();
const results = {};
let failed = false;
async function test(name, fn) {
  // E2E_ONLY=text runs only the tests whose name contains it (while debugging one).
  if (process.env.E2E_ONLY && !name.includes(process.env.E2E_ONLY)) return;
  const t0 = Date.now();
  try {
    await fn();
    console.log(`ok   ${name} (${((Date.now() - t0) / 1000).toFixed(1)} s)`);
  } catch (e) {
    failed = true;
    console.log(`FAIL ${name}: ${e.stack || e}`);
  }
}
// Pages at 20 fps in 480x270 (e2e/pages.mjs); the first-person test (the full window, its
// centre mark and frame time) draws at the browser's own rate in 1280x720, and so does
// every page when the docs' screenshots are taken.
const FULL = { viewport: FULL_VIEWPORT, fps: 0 };
const SMALL = DOCS ? FULL : { viewport: SMALL_VIEWPORT, fps: 20 };
const newPage = async ({ viewport, fps } = SMALL) => {
  const ctx = await browser.newContext({ viewport });
  await paceFrames(ctx, fps);
  return ctx.newPage();
};

/** A participant arriving at `link` answers every step up to the practice game. */
async function arriveAndAnswer(link, pid, d) {
  const p = await newPage();
  await p.goto(`${link}&PROLIFIC_PID=${pid}&STUDY_ID=${d.study}&SESSION_ID=s`);
  await p.check("input[name=agree]");
  await p.getByRole("button", { name: "Continue" }).click();
  await p.fill("input[name=age]", d.age);
  await p.selectOption("select[name=gender]", d.gender);
  await p.selectOption("select[name=handedness]", d.handedness);
  await p.selectOption("select[name=gaming]", d.gaming);
  await p.getByRole("button", { name: "Continue" }).click();
  await p.getByRole("button", { name: "I understand" }).click();
  await p.getByText("Controls check").waitFor();
  for (const k of ["w", "a", "s", "d"]) await p.keyboard.press(k);
  await p.hover(".check-box");
  await p.mouse.move(600, 400);
  await p.getByRole("button", { name: "Continue" }).click();
  return p;
}

/** An admin page, logged in as `lab`. */
async function adminPage() {
  const page = await newPage();
  await page.goto(`${base}/admin`);
  await page.fill("input[name=name]", "lab");
  await page.fill("input[name=password]", "correct horse battery");
  await page.getByRole("button", { name: "Log in" }).click();
  await page.getByText("Live rooms").waitFor();
  return page;
}

const ONE = `trial_id,cond_info,trial_length,num_players,num_herder_agents,num_targets,num_obstacles,p1_x,p1_z,p1_ang,t1_x,t1_z
1,e2e,120,1,0,1,0,-30,-20,90,30,25
`;

await test("landing page", async () => {
  const page = await newPage();
  await page.goto(`${base}/`);
  await page.getByText("Play with an artificial partner").waitFor();
  await page.screenshot({ path: path.join(shots, "landing.png") });
  await page.context().close();
});

await test("keys move the herder the right way, logged by the server; a reload resumes", async () => {
  const room = await openRoom({ kind: "solo", conditions_csv: ONE, countdown_s: 1 });
  const page = await newPage();
  await page.goto(`${base}/play?token=${tokenOf(room, 0)}`);
  const s0 = await waitFor(page, (s) => s.phase === "running" && s.own, "running");
  // The key shows in the very next frame (prediction), not a round trip later.
  const same = await page.evaluate(() => new Promise((res) => {
    const s = window.__corral, x0 = s.own.x;
    window.dispatchEvent(new KeyboardEvent("keydown", { code: "KeyW" }));
    requestAnimationFrame(() => res({ x0, x1: s.own.x }));
  }));
  assert.ok(same.x1 > same.x0, `own herder moved in the next frame: ${JSON.stringify(same)}`);
  results.key_to_next_frame_m = same.x1 - same.x0;
  await page.waitForTimeout(1500);
  await page.keyboard.up("KeyW");
  await page.evaluate(() => window.dispatchEvent(new KeyboardEvent("keyup", { code: "KeyW" })));
  const s1 = await waitFor(page, (s) => s.tick > s0.tick + 100, "ticks");
  assert.ok(s1.own.x > s0.own.x + 5, `client saw +x motion: ${s0.own.x} -> ${s1.own.x}`);
  await page.waitForTimeout(600); // one writer batch
  const xs = loggedTicks().sort((a, b) => a.tick - b.tick).map((t) => t.herders[0]);
  const moving = xs.filter((h) => h[5] === 1);
  assert.ok(moving.length > 50, `ticks with W held: ${moving.length}`);
  const first = xs[0], last = xs[xs.length - 1];
  assert.ok(last[0] - first[0] > 5, `server logged +x motion: ${first[0]} -> ${last[0]}`);
  assert.ok(Math.abs(last[1] - first[1]) < 1e-9, "no drift in y");
  // Reload mid-trial: same seat, same trial, the world went on.
  await page.reload();
  // The own herder is drawn from the first frame after the resumed state arrives: wait for it.
  const s2 = await waitFor(page, (s) => s.resumed && s.phase === "running" && s.tick > s1.tick && s.own, "resumed after reload");
  assert.equal(s2.trialIndex, s1.trialIndex);
  assert.ok(Math.abs(s2.own.x - last[0]) < 0.5, "resumed where it was");
  const ev = sql("SELECT COUNT(*) FROM events WHERE kind = 'seat_reconnected'");
  assert.equal(ev[0][0], 1);
  await page.context().close();
});

await test("first-person view shows cows, the CZ and the co-herder; frame time", async () => {
  const csv = `trial_id,cond_info,trial_length,num_players,num_herder_agents,num_targets,num_obstacles,p1_x,p1_z,p1_ang,ha2_x,ha2_z,ha2_ang,t1_x,t1_z,t2_x,t2_z,t3_x,t3_z,t4_x,t4_z,t5_x,t5_z
1,e2e,120,1,1,5,0,0,-16,0,5,14,180,-4,7,3,9,-8,-6,9,-5,12,20
`;
  const room = await openRoom({ kind: "human-aa", conditions_csv: csv, countdown_s: 8 });
  const page = await newPage(FULL);
  await page.goto(`${base}/play?token=${tokenOf(room, 0)}`);
  await waitFor(page, (s) => s.phase === "countdown" && s.own, "countdown");
  await page.waitForTimeout(500);
  await page.screenshot({ path: path.join(shots, "first-person.png") });
  // The view fills the window (no band below it), with a centre mark; the partner is
  // labelled; nothing marks the cows out of view (the thesis' view: markers are a block's
  // option, off by default).
  const look = await page.evaluate(() => {
    const c = document.querySelector("canvas.view"), m = document.querySelector(".centre-mark").getBoundingClientRect();
    return { w: c.clientWidth, h: c.clientHeight, mark: [m.left + m.width / 2, m.top + m.height / 2] };
  });
  assert.deepEqual([look.w, look.h], [1280, 720]);
  assert.ok(Math.abs(look.mark[0] - 640) <= 1 && Math.abs(look.mark[1] - 360) <= 1, `centre mark at ${look.mark}`);
  const seen = await waitFor(page, (s) => s.partners.length === 1, "the partner drawn");
  assert.deepEqual(seen.partners, [{ herder: 1, label: "partner", away: false }]);
  assert.equal(seen.markersShown, 0);
  // Frame time over 4 s with 5 cows and a partner, at 1280x720.
  await waitFor(page, (s) => s.phase === "running", "running", 15000);
  const fps = await page.evaluate(() => new Promise((res) => {
    const s = window.__corral; s.frameMs.length = 0;
    let n = 0; const t0 = performance.now();
    const f = () => { n++; if (performance.now() - t0 < 4000) requestAnimationFrame(f); else res({ frames: n, seconds: (performance.now() - t0) / 1000, work: s.frameMs.slice() }); };
    requestAnimationFrame(f);
  }));
  const work = fps.work.sort((a, b) => a - b);
  results.fps = fps.frames / fps.seconds;
  results.frame_work_ms_p50 = work[Math.floor(work.length / 2)];
  results.frame_work_ms_p95 = work[Math.floor(work.length * 0.95)];
  await page.keyboard.press("F2");
  await page.waitForTimeout(300);
  await page.screenshot({ path: path.join(shots, "first-person-debug.png") });
  await page.context().close();
});

await test("cow markers (a block's option) point the way to the cows out of view, and the trial records them", async () => {
  // Facing +y with every cow behind: each gets a marker at the side of the screen.
  const csv = `trial_id,cond_info,trial_length,num_players,num_herder_agents,num_targets,num_obstacles,p1_x,p1_z,p1_ang,t1_x,t1_z,t2_x,t2_z,t3_x,t3_z
1,e2e,60,1,0,3,0,0,10,0,-10,-10,12,-14,20,3
`;
  const room = await openRoom({ kind: "solo", conditions_csv: csv, countdown_s: 30, cow_markers: true });
  const page = await newPage();
  await page.goto(`${base}/play?token=${tokenOf(room, 0)}`);
  const s = await waitFor(page, (s) => s.phase === "countdown" && s.own && s.markersShown > 0, "markers");
  assert.ok(s.markersShown >= 2, `markers: ${s.markersShown}`);
  const spans = await page.locator(".cow-markers span:not([hidden])").count();
  assert.equal(spans, s.markersShown);
  await page.screenshot({ path: path.join(shots, "cow-markers.png") });
  await page.context().close();
  const [[params]] = sql("SELECT params FROM trials WHERE room_id = ?", room.room_id);
  assert.equal(JSON.parse(params).display.cow_markers, true);
});

await test("two browsers pair up and finish a trial together; pause overlay", async () => {
  const csv = `trial_id,cond_info,trial_length,num_players,num_herder_agents,num_targets,num_obstacles,p1_x,p1_z,p1_ang,p2_x,p2_z,p2_ang,t1_x,t1_z
1,e2e,90,2,0,1,0,16.5,0,-90,-40,-30,45,6,0
`;
  const room = await openRoom({ kind: "human-human", conditions_csv: csv, countdown_s: 1, inter_trial_s: 5, grace_s: 20 });
  const a = await newPage(), b = await newPage();
  await a.goto(`${base}/play?token=${tokenOf(room, 0)}`);
  await waitFor(a, (s) => s.phase === "lobby" || s.phase === "countdown", "lobby");
  await a.screenshot({ path: path.join(shots, "lobby.png") });
  await b.goto(`${base}/play?token=${tokenOf(room, 1)}`);
  await waitFor(a, (s) => s.phase === "running", "running");
  await waitFor(b, (s) => s.phase === "running", "running");
  // Player A walks the cow in, as a careful person would, with W/A/S/D at a fixed yaw:
  // stand just outside the cow's 10 m influence radius on the far side from the zone,
  // step in while it would stop short of the zone, step out when it would not, and walk
  // round it (outside the radius) when it has come to rest on the wrong side. The
  // repulsion is 20 / d m/s^2 inside the radius (2 m/s^2 at its edge), so every moment
  // spent inside is velocity the cow coasts on (5 s per m/s): a page that stalls with a
  // key held keeps walking (the room repeats the last input until the next one arrives),
  // so a stall can push the cow through the zone. Walking round and pushing back, as a
  // person would, is what makes this hold on a loaded machine. The cow is read from the
  // newest snapshot (the server's state).
  const press = (page, code, down) => page.evaluate(([c, d]) => window.dispatchEvent(new KeyboardEvent(d ? "keydown" : "keyup", { code: c })), [code, down]);
  const held = new Set();
  const setKeys = async (want) => {
    for (const k of [...held]) if (!want.includes(k)) { await press(a, k, false); held.delete(k); }
    for (const k of want) if (!held.has(k)) { await press(a, k, true); held.add(k); }
  };
  // The keys whose walking direction (prediction.ts `velocity`) is closest to (dx, dy).
  const keysToward = (dx, dy, yaw) => {
    const f = [Math.sin(yaw), Math.cos(yaw)], r = [Math.cos(yaw), -Math.sin(yaw)];
    let best = [], bestDot = -Infinity;
    for (const fw of [-1, 0, 1]) for (const rt of [-1, 0, 1]) {
      if (!fw && !rt) continue;
      const x = f[0] * fw + r[0] * rt, y = f[1] * fw + r[1] * rt;
      const dot = (x * dx + y * dy) / Math.hypot(x, y);
      if (dot > bestDot) { bestDot = dot; best = [...(fw > 0 ? ["KeyW"] : fw < 0 ? ["KeyS"] : []), ...(rt > 0 ? ["KeyD"] : rt < 0 ? ["KeyA"] : [])]; }
    }
    return best;
  };
  const t0 = Date.now();
  let pushes = 0, lastMode = null;
  for (;;) {
    const s = await state(a);
    if (s.lastOutcome || Date.now() - t0 > 70000) break;
    const t = s.targets[0], me = s.own;
    const rest = [t.x + t.vx / 0.2, t.y + t.vy / 0.2], restR = Math.hypot(...rest);
    const rel = [me.x - t.x, me.y - t.y], dist = Math.hypot(...rel);
    // The stand-off point: behind where the cow would stop, seen from the zone's centre.
    const u = [rest[0] / (restR || 1), rest[1] / (restR || 1)];
    const g = [t.x + u[0] * 10.3, t.y + u[1] * 10.3], toG = [g[0] - me.x, g[1] - me.y];
    let mode, dir = null;
    if (restR <= 3) {
      mode = "out"; // it will stop in the zone: leave the radius and stand
      if (dist < 10.6) dir = rel;
    } else if (Math.hypot(...toG) > 0.7) {
      // Walk there, round the cow outside the radius (along the circle, outwards inside it).
      mode = "round";
      const tan = [-rel[1] / dist, rel[0] / dist];
      const side = tan[0] * toG[0] + tan[1] * toG[1] >= 0 ? 1 : -1;
      const out = dist < 10.6 ? 2 : 0;
      dir = dist < 12.5 ? [side * tan[0] + out * rel[0] / dist, side * tan[1] + out * rel[1] / dist] : toG;
    } else if (dist >= 10.0) {
      // A short step in: the cow flees the herder standing there and so leaves the radius
      // by itself, which bounds the push whatever the page's delay.
      mode = "push";
      pushes++;
      await setKeys(keysToward(-rel[0], -rel[1], s.yaw));
      await a.waitForTimeout(100);
      await setKeys([]);
      continue;
    } else {
      mode = "out";
      dir = rel;
    }
    const want = dir ? keysToward(dir[0], dir[1], s.yaw) : [];
    if (process.env.E2E_TRACE && mode !== lastMode) console.log(JSON.stringify({ t: Date.now() - t0, tick: s.tick, cow: [t.x, t.y, t.vx, t.vy], own: [me.x, me.y], rest, dist, mode, want, pushes }));
    lastMode = mode;
    await setKeys(want);
    await a.waitForTimeout(40);
  }
  await setKeys([]);
  const endA = await waitFor(a, (s) => s.lastOutcome, "trial end", 40000);
  const endB = await waitFor(b, (s) => s.lastOutcome, "trial end", 5000);
  assert.equal(endA.lastOutcome, "contained");
  assert.equal(endB.lastOutcome, "contained");
  await a.screenshot({ path: path.join(shots, "inter-trial.png") });
  // The log writer commits in batches (every 250 ms, `batch_interval`): the pages can see
  // the end before the log has it. Read it until it does, for a few batches at most.
  let trials;
  for (const until = Date.now() + 3000; ; await a.waitForTimeout(100)) {
    trials = sql("SELECT outcome FROM trials WHERE room_id = ?", room.room_id);
    if (trials[0]?.[0] !== "running" || Date.now() > until) break;
  }
  assert.deepEqual(trials, [["contained"]]);
  // Partner B leaves: A sees the pause overlay with the time left.
  await b.context().close();
  await waitFor(a, (s) => s.phase === "finished" || s.phase === "paused", "pause or end", 10000);
  // The partner is greyed and labelled away while their seat is empty.
  const away = await waitFor(a, (s) => s.partners.length === 1 && s.partners[0].away, "the partner drawn away", 5000);
  assert.equal(away.partners[0].label, "partner (away)");
  await a.screenshot({ path: path.join(shots, "after-partner-left.png") });
  await a.context().close();
});

await test("participant flow: link, consent, demographics, instructions, controls, practice; reloads resume", async () => {
  const page = await newPage();
  await page.goto(`${base}/join?PROLIFIC_PID=e2e01&STUDY_ID=study1&SESSION_ID=s1`);
  await page.waitForURL(/\/p\/[0-9a-f]{32}$/);
  const token = page.url().split("/p/")[1];
  await page.getByText("Consent", { exact: true }).waitFor();
  await page.screenshot({ path: path.join(shots, "flow-consent.png") });
  await page.getByRole("button", { name: "Continue" }).click();
  await page.getByText("Please tick the box").waitFor(); // refused without the tick
  await page.check("input[name=agree]");
  await page.getByRole("button", { name: "Continue" }).click();
  await page.getByText("About you").waitFor();
  await page.reload(); // a reload comes back to the same step
  await page.getByText("About you").waitFor();
  await page.fill("input[name=age]", "34");
  await page.selectOption("select[name=gender]", "female");
  await page.selectOption("select[name=handedness]", "right");
  await page.selectOption("select[name=gaming]", "weekly");
  await page.screenshot({ path: path.join(shots, "flow-demographics.png") });
  await page.getByRole("button", { name: "Continue" }).click();
  await page.getByText("How to play").waitFor();
  // The instructions picture the real scene (the zone labelled) and say what comes: the
  // demo flow's two practice and three paired trials.
  await page.locator(".picture-label.zone").waitFor();
  assert.match(await page.locator(".plan").textContent(), /^You will play 5 trials\. Each ends when every cow is in the red zone, or after \d+ s at most\.$/);
  await page.waitForFunction(() => { const i = document.querySelector(".picture img"); return i && i.complete && i.naturalWidth > 0; });
  const drawn = await page.evaluate(() => {
    const c = document.querySelector(".picture img"), g = document.createElement("canvas");
    g.width = c.naturalWidth; g.height = c.naturalHeight;
    const x = g.getContext("2d"); x.drawImage(c, 0, 0);
    const d = x.getImageData(0, 0, g.width, g.height).data;
    let red = 0, sky = 0;
    for (let i = 0; i < d.length; i += 4 * 7) { if (d[i] > 150 && d[i + 1] < 110 && d[i + 2] < 110) red++; if (d[i + 2] > 200 && d[i] < 190) sky++; }
    return { red, sky };
  });
  assert.ok(drawn.red > 50 && drawn.sky > 500, `the picture shows the zone and the sky: ${JSON.stringify(drawn)}`);
  await page.screenshot({ path: path.join(shots, "flow-instructions.png") });
  await page.getByRole("button", { name: "I understand" }).click();
  await page.getByText("Controls check").waitFor();
  for (const k of ["w", "a", "s", "d"]) await page.keyboard.press(k);
  await page.hover(".check-box");
  await page.mouse.move(640, 420);
  await page.screenshot({ path: path.join(shots, "flow-controls.png") });
  await page.getByRole("button", { name: "Continue" }).click();
  // Practice: the first-person game.
  const s0 = await waitFor(page, (s) => s.phase === "running" && s.own, "practice running");
  await page.screenshot({ path: path.join(shots, "flow-practice.png") });
  await page.evaluate(() => window.dispatchEvent(new KeyboardEvent("keydown", { code: "KeyW" })));
  await page.waitForTimeout(1500);
  await page.evaluate(() => window.dispatchEvent(new KeyboardEvent("keyup", { code: "KeyW" })));
  await page.waitForTimeout(600);
  const [[roomId]] = sql("SELECT room_id FROM participants WHERE prolific_pid = 'e2e01'");
  const trials = new Set(sql("SELECT id FROM trials WHERE room_id = ?", roomId).map(([id]) => id));
  const hs = loggedTicks().filter((t) => trials.has(t.trial_id)).sort((a, b) => a.tick - b.tick).map((t) => t.herders[0]);
  const first = hs[0], last = hs[hs.length - 1];
  const dx = last[0] - first[0], dy = last[1] - first[1], n = Math.hypot(dx, dy);
  const yaw = first[2]; // the start heading of the practice trial (the demo study shuffles them)
  assert.ok(n > 5, `moved ${n} m`);
  assert.ok((dx * Math.sin(yaw) + dy * Math.cos(yaw)) / n > 0.99, `moved along the yaw: ${dx}, ${dy}`);
  // A reload mid-practice resumes the same trial.
  await page.reload();
  const s1 = await waitFor(page, (s) => s.resumed && s.phase === "running", "practice resumed");
  assert.equal(s1.trialIndex, s0.trialIndex);
  const [[step, demo]] = sql("SELECT step, demographics FROM participants WHERE prolific_pid = 'e2e01'");
  assert.equal(step, "practice");
  assert.deepEqual(JSON.parse(demo), { age: 34, gender: "female", handedness: "right", gaming: "weekly" });
  assert.equal(token.length, 32);
  await page.context().close();
});

await test("admin: login, study from the shipped file, slot, participants in the live monitor and export, replay", async () => {
  const made = spawnSync(bin, ["admin", "create-user", "lab", "--db", db], { input: "correct horse battery\n", encoding: "utf8" });
  assert.equal(made.status, 0, made.stderr);
  const page = await newPage();
  await page.goto(`${base}/admin`);
  await page.fill("input[name=name]", "lab");
  await page.fill("input[name=password]", "wrong password!");
  await page.getByRole("button", { name: "Log in" }).click();
  await page.getByText("wrong name or password").waitFor();
  await page.fill("input[name=password]", "correct horse battery");
  await page.getByRole("button", { name: "Log in" }).click();
  await page.getByText("Live rooms").waitFor();
  // The shipped learned co-herders are listed with their cards' numbers.
  await page.locator("table.models code", { hasText: "onnx:hs-drl" }).waitFor();
  assert.ok((await page.locator("table.models").textContent()).includes("onnx:sp-drl"));
  await page.selectOption("#shipped", "human-aa.toml");
  await page.getByRole("button", { name: "Create study from shipped design" }).click();
  await page.getByText("Human with an artificial co-herder").waitFor();
  const study = page.locator(".study", { hasText: "Human with an artificial co-herder" });
  await study.getByRole("button", { name: "Schedule a slot (now)" }).click();
  const slotCode = page.locator(".study", { hasText: "Human with an artificial co-herder" }).locator("code.slot-link").first();
  await slotCode.waitFor();
  const slotLink = await slotCode.textContent();
  // Two participants arrive through the slot link and reach their practice.
  const ps = [];
  for (const pid of ["P-ONE", "P-TWO"]) {
    const p = await arriveAndAnswer(slotLink, pid, { study: "e2e", age: "29", gender: "male", handedness: "left", gaming: "daily" });
    await waitFor(p, (s) => s.phase === "running", "practice running");
    ps.push(p);
  }
  // A quick AA+AA room (the HS-DRL model beside SCA), opened by the admin, to have a
  // finished trial to replay.
  const opened = await page.evaluate(async () => {
    const me = await (await fetch("/api/admin/me")).json();
    const r = await fetch("/api/admin/rooms", { method: "POST", headers: { "content-type": "application/json", "x-csrf-token": me.csrf }, body: JSON.stringify({ kind: "aa-aa", trials: "3", countdown_s: 0, time_limit_s: 4, policy: "onnx:hs-drl,sca" }) });
    return r.json();
  });
  assert.ok(opened.room_id, `the AA+AA room: ${JSON.stringify(opened)}`);
  // The live monitor shows the participants' rooms; watch one live.
  await page.waitForFunction(() => document.querySelectorAll("table.rooms tr[data-room]").length >= 3, null, { timeout: 10000 });
  // (The participants' browsers render in software here; close them before screenshots.
  // Their rooms stay, paused, in the monitor.)
  for (const p of ps) await p.context().close();
  await page.locator("button.watch").last().click();
  await page.waitForTimeout(1500);
  // The AA+AA room's seats show their decision times (measured in the server).
  await page.waitForFunction((room) => [...document.querySelectorAll("table.rooms tr[data-room]")].some((r) => r.getAttribute("data-room") === String(room) && /h0 AA \S+ AA [0-9.]+ \/ [0-9.]+ µs[\s\S]*h1 AA \S+ AA [0-9.]+ \/ [0-9.]+ µs/.test(r.textContent)), opened.room_id, { timeout: 10000 });
  await page.screenshot({ path: path.join(shots, "admin-monitor.png"), fullPage: true });
  const participants = await page.locator("#participants").textContent();
  assert.ok(participants.includes("P-ONE") && participants.includes("P-TWO"), participants);
  // Replay the finished AA+AA trial.
  await page.waitForTimeout(4500);
  const [[trialId]] = sql("SELECT id FROM trials WHERE room_id = ?", opened.room_id);
  await page.goto(`${base}/admin/replay/${trialId}`);
  await page.getByRole("button", { name: "play" }).click();
  await page.selectOption("#speed", "4");
  await page.waitForFunction(() => Number(document.body.dataset.replayTick) > 100, null, { timeout: 10000 });
  await page.screenshot({ path: path.join(shots, "admin-replay.png") });
  // The export holds the participants' trials.
  const zipBytes = await page.evaluate(async () => new Uint8Array(await (await fetch("/api/admin/export?format=tidy")).arrayBuffer()).length);
  assert.ok(zipBytes > 1000);
  const practiceRooms = sql("SELECT room_id FROM participants WHERE prolific_pid IN ('P-ONE', 'P-TWO')").map((r) => r[0]);
  const out = path.join(path.dirname(db), "export");
  const ex = spawnSync(bin, ["export", "--db", db, "--format", "tidy", "--out", out], { encoding: "utf8" });
  assert.equal(ex.status, 0, ex.stderr);
  const trialsCsv = spawnSync("python3", ["-c", "import sys; print(open(sys.argv[1]).read())", path.join(out, "trials.csv")], { encoding: "utf8" }).stdout;
  for (const room of practiceRooms) assert.ok(trialsCsv.split("\n").some((l) => l.split(",")[1] === String(room)), `room ${room} in the export`);
  await page.context().close();
});

await test("admin: a message reaches a participant's screen; ending their room sends them to their ending page", async () => {
  const admin = await adminPage();
  const p = await arriveAndAnswer(`${base}/join?lang=en`, "P-END", { study: "e2e", age: "33", gender: "female", handedness: "right", gaming: "never" });
  await waitFor(p, (s) => s.phase === "running", "practice running");
  const [[room]] = sql("SELECT room_id FROM participants WHERE prolific_pid = 'P-END'");
  const row = admin.locator(`table.rooms tr[data-room="${room}"]`);
  await row.waitFor();
  // The row says what the room is: the study, its block, who holds the seat.
  assert.match(await row.textContent(), /Demo study · practice \(practice\)[\s\S]*h0 participant \d+/);
  admin.once("dialog", (d) => d.accept("The study pauses for 5 minutes at 14:00."));
  await row.locator("button.message").click();
  await p.locator(".room-notice:not(.hidden)", { hasText: "The study pauses for 5 minutes at 14:00." }).waitFor({ timeout: 5000 });
  await p.screenshot({ path: path.join(shots, "room-notice.png") });
  admin.once("dialog", (d) => d.accept("ended from the e2e test"));
  await admin.locator(`table.rooms tr[data-room="${room}"] button.end`).click();
  await p.waitForFunction(() => document.body.dataset.step === "debrief", null, { timeout: 15000 });
  const [[outcome]] = sql("SELECT outcome FROM participants WHERE prolific_pid = 'P-END'");
  assert.equal(outcome, "interrupted");
  const events = sql("SELECT kind, data FROM events WHERE room_id = ? AND kind IN ('admin_message', 'admin_ended') ORDER BY id", room);
  assert.deepEqual(events.map((e) => e[0]), ["admin_message", "admin_ended"]);
  await p.context().close();
  await admin.context().close();
});

await test("admin: a human-human study from a TOML file; two arrivals in a slot are paired", async () => {
  const toml = `name = "Quick pairs"
seed = 3
partner = "human"
lobby_timeout_s = 60
lobby_fallback = "end"
countdown_s = 0
inter_trial_s = 0.5
consent = "Quick paired study."
completion_codes = { completed = "PAIR-OK", no_partner = "PAIR-NP", interrupted = "PAIR-INT" }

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
time_limit_s = 30
`;
  const page = await adminPage();
  await page.locator("summary", { hasText: "or from a study file" }).click();
  await page.fill("#study-toml", toml);
  await page.getByRole("button", { name: "Create study from this file" }).click();
  const study = page.locator(".study", { hasText: "Quick pairs" });
  await study.waitFor();
  await study.getByRole("button", { name: "Schedule a slot (now)" }).click();
  const code = study.locator("code.slot-link").first();
  await code.waitFor();
  const link = await code.textContent();
  const ps = [];
  for (const pid of ["PAIR-A", "PAIR-B"]) {
    ps.push(await arriveAndAnswer(link, pid, { study: "pairs", age: "31", gender: "female", handedness: "right", gaming: "never" }));
  }
  // The 0.5 s practice ends; both meet in the slot's lobby and play the paired trial.
  for (const p of ps) await waitFor(p, (s) => s.phase === "running" && s.others.length === 1 && s.herder !== null, "paired trial", 30000);
  const [[ha], [hb]] = [sql("SELECT room_id FROM participants WHERE prolific_pid = 'PAIR-A'")[0], sql("SELECT room_id FROM participants WHERE prolific_pid = 'PAIR-B'")[0]];
  assert.equal(ha, hb, "the pair shares a room");
  const [[kind]] = sql("SELECT kind FROM rooms WHERE id = ?", ha);
  assert.equal(kind, "human-human");
  await ps[0].screenshot({ path: path.join(shots, "study-pair.png") });
  await page.waitForFunction((room) => [...document.querySelectorAll("table.rooms tr[data-room]")].some((r) => r.getAttribute("data-room") === String(room) && r.textContent.includes("human-human")), ha, { timeout: 10000 });
  for (const p of ps) await p.context().close();
  await page.context().close();
});

await test("attention: a tab hidden for 5 s and a window blur are measured, stored and exported", async () => {
  // One 9 s trial alone; the cow is far from the zone, so it runs to its time limit.
  const csv = `trial_id,cond_info,trial_length,num_players,num_herder_agents,num_targets,num_obstacles,p1_x,p1_z,p1_ang,t1_x,t1_z
1,e2e,9,1,0,1,0,-30,-20,90,30,25
`;
  const room = await openRoom({ kind: "solo", conditions_csv: csv, countdown_s: 0.5, inter_trial_s: 3 });
  const page = await newPage();
  await page.goto(`${base}/play?token=${tokenOf(room, 0)}`);
  await waitFor(page, (s) => s.phase === "running", "running");
  await page.keyboard.down("KeyW");
  await page.waitForTimeout(400);
  await page.keyboard.up("KeyW");
  // Headless Chromium keeps every page visible (no window is ever occluded), so the tab
  // switch is the document saying it is hidden: the page's own visibilitychange handler
  // runs, the clock is real.
  await page.evaluate(() => {
    Object.defineProperty(document, "hidden", { configurable: true, get: () => true });
    Object.defineProperty(document, "visibilityState", { configurable: true, get: () => "hidden" });
    document.dispatchEvent(new Event("visibilitychange"));
  });
  await page.waitForTimeout(5000);
  await page.evaluate(() => {
    delete document.hidden;
    delete document.visibilityState;
    document.dispatchEvent(new Event("visibilitychange"));
  });
  // The window losing focus for 0.3 s (another window in front): Playwright emulates a
  // focused page, so the window's own blur and focus events stand for it.
  await page.evaluate(() => window.dispatchEvent(new Event("blur")));
  await page.waitForTimeout(300);
  await page.evaluate(() => window.dispatchEvent(new Event("focus")));
  await waitFor(page, (s) => s.lastOutcome !== null, "the trial's end", 15000);
  await page.waitForTimeout(800); // the report, then a writer batch
  const [[trialId]] = sql("SELECT id FROM trials WHERE room_id = ?", room.room_id);
  const rows = sql("SELECT hidden_s, hidden_count, blur_count, blur_s, observed_s, frames, fps_median, keyboard_layout, flags FROM trial_attention WHERE trial_id = ?", trialId);
  assert.equal(rows.length, 1, `one report: ${JSON.stringify(rows)}`);
  const [hidden, hiddenCount, blurs, blurS, observed, frames, fps, layout, flags] = rows[0];
  assert.ok(hidden > 4.8 && hidden < 5.6, `hidden ${hidden} s for a 5 s hide`);
  assert.equal(hiddenCount, 1);
  assert.ok(blurs === 1 && blurS > 0.25 && blurS < 0.8, `one blur of 0.3 s: ${blurs}, ${blurS} s`);
  assert.ok(observed > 8 && observed < 9.6, `observed ${observed} s of a 9 s trial`);
  assert.ok(frames > 100 && fps > 10, `frames ${frames}, median ${fps} fps`);
  assert.equal(layout, "qwerty", "the W press named the layout");
  assert.ok(flags.split(",").includes("hidden"), `flagged: ${flags}`);
  results.attention_hidden_s = hidden;
  // In the export, with the trial.
  const out = mkdtempSync(path.join(tmpdir(), "corral-e2e-attention-"));
  const r = spawnSync(bin, ["export", "--db", db, "--format", "tidy", "--out", out], { encoding: "utf8" });
  assert.equal(r.status, 0, r.stderr);
  const lines = readFileSync(path.join(out, "attention.csv"), "utf8").trim().split("\n");
  const header = lines[0].split(",");
  const row = lines.slice(1).map((l) => l.split(",")).find((c) => Number(c[header.indexOf("trial_id")]) === trialId);
  assert.ok(row, `attention.csv has trial ${trialId}: ${lines.join(" | ")}`);
  assert.equal(Number(row[header.indexOf("hidden_s")]), hidden);
  rmSync(out, { recursive: true, force: true });
  await page.context().close();
});

await browser.close();
server.kill("SIGTERM");
console.log(JSON.stringify({ e2e: results }));
process.exit(failed ? 1 : 0);
