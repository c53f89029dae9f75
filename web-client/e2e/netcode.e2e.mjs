// Netcode in Chromium through the network-conditions harness (`corral netem`: 150 ms
// round trip, σ 14 ms each way, in order): two pages in a human-human room, both walking,
// at 60 and at 20 frames per second — own-herder corrections and partner frozen frames
// measured per drawn frame; a reload mid-trial moves the herder in the next frames; a
// silent page loses its seat within the pong deadline and the room pauses; a newer page
// with the seat's token takes it over from a stale one. Run from web-client/ after
// `npm run build` and a release build of the server: `node e2e/netcode.e2e.mjs`.

import { spawn } from "node:child_process";
import { mkdtempSync } from "node:fs";
import { tmpdir } from "node:os";
import path from "node:path";
import assert from "node:assert/strict";
import { launchChromium, paceFrames } from "./pages.mjs";

const here = path.dirname(new URL(import.meta.url).pathname);
const bin = path.resolve(here, "../../target/release/corral");
const db = path.join(mkdtempSync(path.join(tmpdir(), "corral-netcode-")), "corral.db");
const PONG_TIMEOUT_S = 3, STALE_AFTER_S = 1;
const LINK = { delay: 75, jitter: 14 };

function start(args, pattern) {
  const p = spawn(bin, args, { stdio: ["ignore", "pipe", "inherit"] });
  const addr = new Promise((resolve, reject) => {
    p.stdout.on("data", (d) => {
      const m = pattern.exec(String(d));
      if (m) resolve(m[1]);
    });
    p.on("exit", (c) => reject(new Error(`${args[0]} exited ${c}`)));
  });
  return { p, addr };
}
const server = start(["serve", "--addr", "127.0.0.1:0", "--db", db, "--no-demo", "--custom-rooms", "--web", path.resolve(here, "../dist"),
  "--pong-timeout", String(PONG_TIMEOUT_S), "--stale-after", String(STALE_AFTER_S)], /serving on http:\/\/([0-9.:]+)/);
const direct = `http://${await server.addr}`;
const netem = start(["netem", "--listen", "127.0.0.1:0", "--upstream", (await server.addr), "--delay-ms", String(LINK.delay),
  "--jitter-ms", String(LINK.jitter)], /netem on ([0-9.:]+)/);
const base = `http://${await netem.addr}`;

async function openRoom(req) {
  const r = await fetch(`${direct}/api/rooms`, { method: "POST", headers: { "content-type": "application/json" }, body: JSON.stringify(req) });
  const body = await r.json();
  assert.equal(r.status, 201, JSON.stringify(body));
  return body;
}
const tokenOf = (room, h) => room.seats[h].token;
const state = (page) => page.evaluate(() => {
  if (!window.__corral) return null;
  const s = JSON.parse(JSON.stringify(window.__corral));
  s.net.arrivals = window.__arrivals;
  return s;
});
async function waitFor(page, pred, what, ms = 20000) {
  const t0 = Date.now();
  for (;;) {
    const s = await state(page);
    if (s && pred(s)) return s;
    if (Date.now() - t0 > ms) throw new Error(`timed out waiting for ${what}: ${JSON.stringify(s && { phase: s.phase, tick: s.tick, own: s.own })}`);
    await page.waitForTimeout(50);
  }
}

const browser = await launchChromium(["--disable-background-timer-throttling", "--disable-renderer-backgrounding",
  "--disable-backgrounding-occluded-windows"]);
const results = {};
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
/** A page; at `fps` < 60 its frame loop is paced by a requestAnimationFrame shim. */
async function newPage(fps = 60) {
  const ctx = await browser.newContext({ viewport: { width: 400, height: 225 } });
  // When each message reached the page (its handler's turn on the main thread), to tell a
  // late link from a still partner or a busy page when a freeze is reported; with
  // E2E_NET_TRACE, every snapshot's acks and every input too (written to /tmp).
  await ctx.addInitScript((trace) => {
    const arrivals = (window.__arrivals = []);
    const Ws = window.WebSocket;
    window.__trace = trace ? [] : null;
    const send = Ws.prototype.send;
    Ws.prototype.send = function (x) {
      if (window.__trace && typeof x === "string" && x.includes('"input"') && window.__trace.length < 3000) window.__trace.push(["in", Math.round(performance.now()), x]);
      return send.call(this, x);
    };
    window.WebSocket = class extends Ws {
      constructor(...a) {
        super(...a);
        this.addEventListener("message", (e) => {
          arrivals.push([performance.now(), typeof e.data === "string" ? e.data.length : e.data.byteLength ?? e.data.size]);
          if (arrivals.length > 4000) arrivals.shift();
          if (window.__trace && typeof e.data === "string" && window.__trace.length < 3000) window.__trace.push(["text", Math.round(performance.now()), e.data.slice(0, 80)]);
          if (window.__trace && e.data instanceof ArrayBuffer && window.__trace.length < 3000) {
            const d = new DataView(e.data);
            const seats = d.getUint8(2);
            const s = [];
            for (let k = 0; k < seats; k++) s.push([d.getUint32(28 + 12 * k, true), d.getUint32(32 + 12 * k, true), d.getInt32(36 + 12 * k, true)]);
            window.__trace.push(["snap", Math.round(performance.now()), d.getUint8(1), d.getFloat64(8, true), +d.getFloat64(16, true).toFixed(2), JSON.stringify(s), window.__corral?.net?.corrections?.slice(-1)[0]]);
          }
        });
      }
    };
  }, !!process.env.E2E_NET_TRACE);
  await paceFrames(ctx, fps);
  return ctx.newPage();
}
const press = (page, code, down) => page.evaluate(([c, d]) => window.dispatchEvent(new KeyboardEvent(d ? "keydown" : "keyup", { code: c })), [code, down]);

// Two herders on long diagonals, far from the cow: they walk for the whole measurement.
const WALK = `trial_id,cond_info,trial_length,num_players,num_herder_agents,num_targets,num_obstacles,p1_x,p1_z,p1_ang,p2_x,p2_z,p2_ang,t1_x,t1_z
1,e2e,120,2,0,1,0,-55,-40,60,-55,40,120,45,0
`;

async function pair(fps, walk = false) {
  const room = await openRoom({ kind: "human-human", conditions_csv: WALK, countdown_s: 2, grace_s: 30 });
  const a = await newPage(fps), b = await newPage(fps);
  await a.goto(`${base}/play?token=${tokenOf(room, 0)}`);
  await b.goto(`${base}/play?token=${tokenOf(room, 1)}`);
  if (walk) {
    // Both hold W from the countdown: each walks from the trial's first tick, so every
    // frame from the first running one has a moving partner to draw.
    await waitFor(a, (s) => s.phase === "countdown", "countdown", 30000);
    await waitFor(b, (s) => s.phase === "countdown", "countdown", 30000);
    for (const p of [a, b]) await press(p, "KeyW", true);
  }
  await waitFor(a, (s) => s.phase === "running" && s.others.length === 1, "running", 30000);
  await waitFor(b, (s) => s.phase === "running" && s.others.length === 1, "running", 30000);
  return { room, a, b };
}

/** The frames of `net` within `ms` of its first. */
function firstMs(net, ms) {
  const n = net.frameAt.filter((t) => t <= net.frameAt[0] + ms).length;
  return { ...net, corrections: net.corrections.slice(0, n), partnerFrozen: net.partnerFrozen.slice(0, n), frameAt: net.frameAt.slice(0, n), bufferAt: net.bufferAt.slice(0, n) };
}

/** Each run of frozen frames: when (ms after the first frame), how long, the buffer then
 * (ticks ahead of the drawn moment), and the longest gap between messages around it. */
function freezes(net) {
  const out = [];
  const t0 = net.frameAt[0];
  for (let i = 0; i < net.partnerFrozen.length; i++) {
    if (!net.partnerFrozen[i] || (i > 0 && net.partnerFrozen[i - 1])) continue;
    let j = i;
    while (j + 1 < net.partnerFrozen.length && net.partnerFrozen[j + 1]) j++;
    const from = net.frameAt[Math.max(0, i - 1)], to = net.frameAt[j];
    const near = (net.arrivals ?? []).filter(([at]) => at >= from - 400 && at <= to + 100).map(([at]) => at);
    let gap = 0, gapEnd = null;
    for (let k = 1; k < near.length; k++) if (near[k] - near[k - 1] > gap) { gap = near[k] - near[k - 1]; gapEnd = near[k]; }
    const frameGaps = net.frameAt.slice(Math.max(1, i - 3), j + 2).map((t, k, a) => Math.round(t - (k ? a[k - 1] : net.frameAt[Math.max(0, i - 4)])));
    out.push({ at_ms: Math.round(from - t0), ms: Math.round(to - from), buffer_ticks: net.bufferAt?.slice(i, j + 1).map((b) => +b.toFixed(1)),
      message_gap_ms: Math.round(gap), gap_ends_ms: gapEnd === null ? null : Math.round(gapEnd - t0), frame_gaps_ms: frameGaps });
  }
  return out;
}

function summarise(net) {
  const c = net.corrections.slice().sort((x, y) => x - y);
  const q = (p) => c[Math.min(c.length - 1, Math.floor(p * c.length))];
  let longest = 0, from = null;
  net.partnerFrozen.forEach((f, i) => {
    if (f && from === null) from = i > 0 ? net.frameAt[i - 1] : net.frameAt[i];
    if (!f) from = null;
    if (f) longest = Math.max(longest, net.frameAt[i] - from);
  });
  return {
    frames: c.length,
    fps: c.length / ((net.frameAt[net.frameAt.length - 1] - net.frameAt[0]) / 1000),
    correction_cm: [q(0.5), q(0.99), c[c.length - 1]].map((v) => +(v * 100).toFixed(2)),
    over_1cm_pct: +(100 * c.filter((v) => v > 0.01).length / c.length).toFixed(2),
    partner_frozen_pct: +(100 * net.partnerFrozen.filter(Boolean).length / net.partnerFrozen.length).toFixed(2),
    longest_freeze_ms: Math.round(longest),
    freezes: freezes(net),
    corrected: net.corrections.map((c, i) => [Math.round(net.frameAt[i] - net.frameAt[0]), +(c * 100).toFixed(1)]).filter(([, c]) => c > 1),
    delay_ticks: +net.delayTicks.toFixed(1),
    min_lead_ms: net.minLead === null ? null : +net.minLead.toFixed(1),
  };
}

/** Two pages holding W from the countdown, 10 s measured from the trial's first running
 * frame (the start-up included: the tick clock and the interpolation delay learnt during
 * the countdown, the inputs sent from its last round trip), and its first 3 s on their own. */
async function walkTogether(fps) {
  const { a, b } = await pair(fps, true);
  await a.waitForTimeout(10000);
  const [sa, sb] = [await state(a), await state(b)];
  if (process.env.E2E_NET_TRACE) {
    const { writeFileSync } = await import("node:fs");
    for (const [n, p] of [["a", a], ["b", b]]) writeFileSync(`/tmp/trace-${fps}-${n}.json`, JSON.stringify(await p.evaluate(() => window.__trace)));
  }
  await a.context().close();
  await b.context().close();
  assert.equal(sa.phase, "running");
  const first = [summarise(firstMs(sa.net, 3000)), summarise(firstMs(sb.net, 3000))];
  const all = [sa, sb].map((s) => ({ ...summarise(s.net), first_input_tick: s.net.firstInputTick }));
  return { first, all };
}

for (const fps of [60, 20]) {
  await test(`through the harness at 150 ms, ${fps} fps: from the first frame, the own herder is not corrected, the partner not frozen`, async () => {
    // The goals (docs/netcode.md): partner frozen and own corrections over 1 cm each in
    // under 1 % of frames, the herders walking from the trial's first step. Headless
    // Chromium renders in software here and shares two cores with the server, the proxy
    // and the other page: its main thread stalls for 100-300 ms at times (a stall at 20 fps
    // is 2-3 frames: 1-1.5 %). So a run that misses is run once more, on a new pair, and
    // both are reported; a regression (before the input queue, 72-75 % of frames were
    // corrected at this round trip; before the countdown's inputs, every trial began with
    // 3-8 frames of a frozen partner) misses both.
    const ok = (x) => x.frames > 60 && x.partner_frozen_pct < 1 && x.over_1cm_pct < 1 && x.first_input_tick !== null && x.first_input_tick <= 3;
    const runs = [await walkTogether(fps)];
    if (!runs[0].all.every(ok)) runs.push(await walkTogether(fps));
    results[`chromium_150ms_${fps}fps_first_3s`] = runs.map((r) => r.first);
    results[`chromium_150ms_${fps}fps`] = runs.map((r) => r.all);
    const last = runs[runs.length - 1];
    for (const x of last.all) assert.ok(ok(x), `frozen < 1 %, corrected < 1 %, walking by tick 3: ${JSON.stringify(runs.map((r) => r.all))}`);
  });
}

await test("a reload mid-trial: the herder moves in the next frames", async () => {
  const { a, b } = await pair(60);
  await press(a, "KeyW", true);
  await a.waitForTimeout(2500); // ~125 inputs into the trial
  await press(a, "KeyW", false);
  await a.reload();
  const s = await waitFor(a, (s) => s.resumed && s.phase === "running" && s.own, "resumed after reload");
  const before = (await state(b)).others[0];
  await press(a, "KeyW", true);
  const t0 = Date.now();
  // The partner sees it move: the room took the new page's inputs.
  const moved = await waitFor(b, (s) => Math.hypot(s.others[0].x - before.x, s.others[0].y - before.y) > 0.3, "partner sees the reloaded herder move", 3000);
  results.reload_to_motion_ms = Date.now() - t0;
  assert.ok(results.reload_to_motion_ms < 1500, `moved ${results.reload_to_motion_ms} ms after the key (150 ms round trip)`);
  const own = (await state(a)).own;
  assert.ok(Math.hypot(own.x - s.own.x, own.y - s.own.y) > 0.3, "and on its own screen");
  assert.ok(moved);
  await a.context().close();
  await b.context().close();
});

await test("a silent page loses its seat within the pong deadline; the room pauses, and resumes when it is back", async () => {
  const { a, b } = await pair(60);
  const cdp = await b.context().newCDPSession(b);
  await cdp.send("Debugger.enable");
  await cdp.send("Debugger.pause"); // the page stops: no pongs, nothing read
  const t0 = Date.now();
  await waitFor(a, (s) => s.phase === "paused", "the room pauses", (PONG_TIMEOUT_S + 4) * 1000);
  results.silent_to_pause_ms = Date.now() - t0;
  assert.ok(results.silent_to_pause_ms < (PONG_TIMEOUT_S + 1.5) * 1000 + 300, `paused after ${results.silent_to_pause_ms} ms`);
  await cdp.send("Debugger.resume");
  await waitFor(b, (s) => s.phase === "running" && s.net.reconnects >= 1, "the page reconnects", 10000);
  await waitFor(a, (s) => s.phase === "running", "the room resumes", 10000);
  await a.context().close();
  await b.context().close();
});

await test("a newer page with the seat's token takes it over from a stale one", async () => {
  const { room, a, b } = await pair(60);
  const cdp = await b.context().newCDPSession(b);
  await cdp.send("Debugger.enable");
  await cdp.send("Debugger.pause");
  await a.waitForTimeout((STALE_AFTER_S + 0.8) * 1000);
  const c = await newPage(60);
  await c.goto(`${base}/play?token=${tokenOf(room, 1)}`);
  const sc = await waitFor(c, (s) => s.resumed && s.phase === "running" && s.own, "the newer page holds the seat", 20000);
  const before = (await state(a)).others[0];
  await press(c, "KeyW", true);
  await waitFor(a, (s) => Math.hypot(s.others[0].x - before.x, s.others[0].y - before.y) > 0.3, "the newer page steers", 5000);
  await cdp.send("Debugger.resume");
  // The stale page, back, is told (close 4001) and does not fight for the seat.
  await b.waitForSelector("text=/continued in another|taken over by another/", { timeout: 10000 });
  assert.equal((await state(b)).net.reconnects, 0, "the stale page did not reconnect");
  assert.ok(sc.herder === 1);
  for (const p of [a, b, c]) await p.context().close();
});

console.log(JSON.stringify(results, null, 1));
await browser.close();
netem.p.kill("SIGTERM");
server.p.kill("SIGTERM");
await new Promise((r) => server.p.on("exit", r));
process.exit(failed ? 1 : 0);
