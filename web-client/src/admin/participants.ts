// The participants screen: each participant's flow, step, consent, answers, condition,
// room, ending and code.

import { esc } from "../html";
import type { JsonValue, ParticipantAttention, ParticipantCondition, ParticipantRow } from "../protocol";
import { when } from "./format";

/** The questionnaire's own columns; other answers share one. */
const STANDARD = ["age", "gender", "handedness", "gaming"];

/** An answer as text. */
const answer = (v: JsonValue | undefined) => (v === undefined || v === null ? "" : typeof v === "object" ? JSON.stringify(v) : String(v));

const condition = (c: ParticipantCondition | null) => (c ? `session ${c.session}${c.aa_condition ? ` · ${esc(c.aa_condition)}` : ""}${c.swap ? " · swapped" : ""}` : "");

/** Their attention over their trials: how many were flagged, by what, and time hidden. */
export const attentionCell = (a: ParticipantAttention | null) => {
  if (!a) return "";
  const hidden = a.hidden_s >= 0.05 ? ` · hidden ${a.hidden_s.toFixed(1)} s` : "";
  if (a.flagged === 0) return `<span class="attention ok">${a.trials} trials ok${hidden}</span>`;
  return `<span class="attention flagged" title="over the study's [attention] thresholds">⚑ ${a.flagged} of ${a.trials} trials: ${esc(a.flags.join(", "))}${hidden}</span>`;
};

/** The participants table, as HTML. */
export function participantsTable(ps: ParticipantRow[]): string {
  return `<table class="participants"><tr><th>id</th><th>flow</th><th>entry</th><th>step</th><th>consent</th><th>age</th><th>gender</th><th>hand</th><th>games</th><th>other answers</th><th>condition</th><th>attention</th><th>room</th><th>ending</th><th>code</th><th>started</th><th>ended</th></tr>
      ${ps.map((p) => {
        const d = p.demographics ?? {};
        const other = Object.entries(d).filter(([k]) => !STANDARD.includes(k)).map(([k, v]) => `${k}: ${answer(v)}`).join("; ");
        return `<tr data-participant="${p.participant_id}"><td>${p.participant_id}</td><td>${esc(p.flow)}${p.language && p.language !== "en" ? ` (${esc(p.language)})` : ""}</td><td>${esc(p.entry)}${p.prolific_pid ? " " + esc(p.prolific_pid) : ""}</td><td>${esc(p.step)}</td><td>${p.consent_at ? "yes" : ""}</td>
        ${STANDARD.map((k) => `<td>${esc(answer(d[k]))}</td>`).join("")}
        <td>${esc(other)}</td>
        <td>${condition(p.condition)}</td><td>${attentionCell(p.attention)}</td><td>${p.room_id ?? ""}</td><td>${esc(p.outcome)}</td><td>${p.completion_code ? `<code>${esc(p.completion_code)}</code>` : ""}</td>
        <td>${esc(when(p.created_at))}</td><td>${esc(when(p.ended_at))}</td></tr>`;
      }).join("")}</table>`;
}
