// The admin screens render the server's typed data; whatever a participant, a study file
// or a model card says reaches the page as text, never as markup.

import { describe, expect, it } from "vitest";
import type { AdminRoom, ModelView, ParticipantRow, StudyDetail, StudySummary, TrialReplay } from "../protocol";
import { modelsTable } from "./models";
import { participantsTable } from "./participants";
import { replayHtml, tickFrame } from "./replay";
import { liveCaption, roomsTable } from "./rooms";
import { esc } from "../html";
import { studyHtml } from "./studies";
import { bytes, diskLine } from "./format";

const EVIL = `<img src=x onerror="alert(1)">`;
const SAFE = "&lt;img src=x onerror=&quot;alert(1)&quot;&gt;";

/** No element but the screen's own: the hostile tag never appears as markup. */
const inert = (html: string) => {
  expect(html).not.toContain("<img");
  expect(html).toContain(SAFE);
};

const participant = (over: Partial<ParticipantRow> = {}): ParticipantRow => ({
  participant_id: 7, flow: "study", entry: "prolific", prolific_pid: "P-1", step: "done", consent_at: "2026-12-15T09:00:00Z",
  demographics: { age: 30, gender: "female", handedness: "right", gaming: "weekly" }, outcome: "completed",
  completion_code: "C0DE", created_at: "2026-12-15T09:00:00Z", ended_at: null, language: "fr", study_id: 1, room_id: 12,
  condition: { session: 3, aa_condition: "HS-DRL", swap: true }, attention: null, ...over,
});

describe("participants screen", () => {
  it("shows each participant's answers, condition and code", () => {
    const html = participantsTable([participant()]);
    expect(html).toContain('data-participant="7"');
    expect(html).toContain("<td>30</td><td>female</td><td>right</td><td>weekly</td>");
    expect(html).toContain("session 3 · HS-DRL · swapped");
    expect(html).toContain("<code>C0DE</code>");
    expect(html).toContain("study (fr)");
  });
  it("flags a participant whose trials went over the study's attention thresholds", () => {
    const ok = participantsTable([participant({ attention: { trials: 12, flagged: 0, flags: [], hidden_s: 0 } })]);
    expect(ok).toContain('class="attention ok">12 trials ok<');
    const flagged = participantsTable([participant({ attention: { trials: 12, flagged: 2, flags: ["hidden", "idle"], hidden_s: 5.04 } })]);
    expect(flagged).toContain('class="attention flagged"');
    expect(flagged).toContain("2 of 12 trials: hidden, idle · hidden 5.0 s");
    expect(participantsTable([participant()])).not.toContain('class="attention');
  });
  it("escapes everything a participant typed or a study named", () => {
    inert(participantsTable([participant({
      prolific_pid: EVIL, step: EVIL, outcome: EVIL, completion_code: EVIL, language: EVIL,
      demographics: { age: EVIL, comments: EVIL, nested: { x: EVIL } }, condition: { session: 0, aa_condition: EVIL, swap: false },
    })]));
  });
});

describe("studies screen", () => {
  const summary: StudySummary = { study_id: 4, name: EVIL, source: "study.toml", created_at: "2026-12-15T09:00:00Z", participants: 2, link: "/join?study=4" };
  const detail: StudyDetail = {
    study_id: 4, design: { name: EVIL }, aa_conditions: [{ name: EVIL, policy: "sca" }, { name: "learned", policy: "onnx:hs-drl" }],
    assignments: [{ participant_id: 9, session: 0, step: EVIL, assignment: { session: 0, aa_condition: 0, swap: false, blocks: [["iniExperimentC", [3, 1, 2]]] } }],
    upcoming: [{ session: 1, aa_condition: 1, swap: true, blocks: [] }, { session: 2, aa_condition: null, swap: false, blocks: [] }],
    slots: [{ slot_id: 1, starts_at: 1_800_000_000, ends_at: 1_800_003_600, capacity: 2, link: `/join?slot="${EVIL}` }], link: "/join?study=4",
  };
  it("names each assignment's AA condition from the study's own list", () => {
    const html = studyHtml(summary, detail, "https://lab.example");
    expect(html).toContain("session 1: AA learned, swapped; session 2: AA –");
    expect(html).toContain("<td>3 1 2</td>");
    expect(html).toContain('data-copy="https://lab.example/join?study=4"');
  });
  it("escapes the study's name, its conditions' names, steps and links", () => {
    const html = studyHtml(summary, detail, "https://lab.example");
    inert(html);
    expect(html).not.toContain(`slot="<`);
  });
});

describe("rooms, models and replay screens", () => {
  it("escape what the server passes on", () => {
    const room: AdminRoom = {
      room_id: 3, kind: EVIL, phase: "running", trial_index: 0, n_trials: 2, finished: false, end_reason: EVIL,
      lateness: { p50_ms: 0.05, p99_ms: 0.1, max_ms: 1.25, ticks: 100 }, trials: [], spectator_token: `"${EVIL}`,
      purpose: "study", study: EVIL, block: EVIL, conditions: EVIL, seat_labels: [EVIL],
      seats: [{ herder: 0, kind: "human", connected: true, joins: 1, rtt_ms: 12.34, offset_ms: 0, input_starved: 3, input_skipped: 0, input_queue: 1, input_lead_ms: 4.25 }],
    };
    const html = roomsTable([room]);
    inert(html);
    expect(html).toContain("● 12.3 ms");
    // What the room is: its study, block, conditions and who holds each seat (escaped).
    expect(html).toContain(`<strong>${esc(EVIL)}</strong> · ${esc(EVIL)}`);
    expect(html).toContain(`h0 ${esc(EVIL)}</span>`);
    expect(html).toContain('<button class="end danger">end</button>');
    expect(roomsTable([{ ...room, finished: true }])).not.toContain("<button");
    const cap = liveCaption({ room: 3, phase: "running", trial: 1, nTrials: 6, leftS: 61.2, contained: 2, cows: 4, labels: [EVIL, "AA sca"] });
    inert(cap);
    expect(cap).toContain("Room 3 · running · trial 2 of 6 · 1:02 left · cows in the zone 2 of 4");
    expect(cap).toContain("h1 AA sca</span>");
    expect(liveCaption({ room: 3, phase: "running", trial: 0, nTrials: 1, leftS: 59.5, contained: 0, cows: 1, labels: [] })).toContain("1:00 left");
    expect(liveCaption({ room: 3, phase: "countdown", trial: 0, nTrials: 6, leftS: null, contained: 0, cows: 4, labels: [] })).not.toContain("left");
    expect(html).toContain("lead 4.3 ms</span>");
    expect(html).toContain("3 starved</span>");
    expect(roomsTable([{ ...room, seats: [{ ...room.seats[0], input_lead_ms: null, input_starved: 0 }] }])).not.toMatch(/lead \d|starved<\/span>/);
    expect(html).toContain("0.05 / 0.10 / 1.25");
    // Each AA seat shows its decision times, and `plan` its plans, late ones marked.
    const seat = room.seats[0];
    const aa = (decisions: AdminRoom["seats"][number]["decisions"]) =>
      roomsTable([{ ...room, kind: "aa-aa", seats: [{ ...seat, kind: "artificial", rtt_ms: null, decisions }] }]);
    expect(aa(undefined)).toContain(" AA</div>");
    expect(aa({ calls: 30, decisions: 0, p50_us: 0, p99_us: 0, max_us: 0 })).toContain(" AA</div>");
    expect(aa({ calls: 320, decisions: 61, p50_us: 24.83, p99_us: 402.2, max_us: 410 })).toContain("AA <span title=\"decision p50 / p99: 61 timed of 320 calls\">24.8 / 402 µs</span></div>");
    const planned = aa({ calls: 320, decisions: 320, p50_us: 1.0, p99_us: 77.8, max_us: 301, plan: { plans: 236, p50_ms: 5.83, p99_ms: 38.2, max_ms: 38.2, missed: 2 } });
    expect(planned).toContain("1.0 / 77.8 µs</span>, plans 5.8 / 38.2 ms <strong class=\"error\">2 late</strong>");
    expect(aa({ calls: 320, decisions: 320, p50_us: 1.0, p99_us: 77.8, max_us: 301, plan: { plans: 236, p50_ms: 5.83, p99_ms: 38.2, max_ms: 38.2, missed: 0 } })).not.toContain("late</strong>");
    const model: ModelView = {
      policy: EVIL, sha256: "ab".repeat(32), decision_us: { p50: 40, p99: 95.4 }, decision_period_s: 1, card: {},
      summary: { training_mode: EVIL, training_steps: 6000640, partner_sca: { trials: 48, success_rate: 1, median_completion_s: 61.9, sca_agreement: 0.9194 }, partner_self: null },
    };
    const m = modelsTable([model]);
    inert(m);
    expect(m).toContain("100 % / 61.9 s");
    expect(m).toContain("– / –");
    expect(m).toContain("95 µs");
    expect(m).toContain("keep-or-switch every 1 s");
    expect(modelsTable([{ ...model, decision_period_s: null }])).toContain("every 0.25 s tick");
  });
  it("replay: the header escapes, and a logged tick becomes a frame", () => {
    const t: TrialReplay = {
      trial_id: 5, room_id: 3, condition_source: EVIL, condition_trial_id: 7, outcome: "contained", duration_s: 61.9, herders: ["human", "artificial"],
      dt: 0.02, field: { half_width: 60, half_depth: 45, cz_radius: 4, dt: 0.02, human_speed: 5, herder_radius: 0.5 },
      ticks: [[0, [[1, 2, 0.5, 0, 0, 1, null]], [[3, 4, 0, 0, true]]]], events: [{ tick: 1, kind: EVIL, data: { note: EVIL } }],
    };
    inert(replayHtml(t));
    expect(tickFrame(t.ticks[0])).toEqual({ herders: [{ x: 1, y: 2, heading: 0.5 }], targets: [{ x: 3, y: 4, contained: true }] });
  });
});

describe("disk line", () => {
  it("says the database's size, growth and free space, and warns in red when low", () => {
    const ok = diskLine({ db_bytes: 3 << 20, disk_free_bytes: 40 * 2 ** 30, db_growth_bytes_per_hour: 2 << 20, min_free_disk_bytes: 2 ** 30, disk_low: false });
    expect(ok).toContain("Database 3.0 MiB, growing 2.0 MiB an hour; 40.0 GiB free on its disk (about 853 days at this rate)");
    expect(ok).not.toContain("disk-low");
    const low = diskLine({ db_bytes: 5 * 2 ** 30, disk_free_bytes: 200 << 20, db_growth_bytes_per_hour: null, min_free_disk_bytes: 2 ** 30, disk_low: true });
    expect(low).toContain("disk-low");
    expect(low).toContain("measuring its growth");
    expect(low).toContain("under the 1.0 GiB warning threshold");
    expect(bytes(512)).toBe("512 B");
  });
});
