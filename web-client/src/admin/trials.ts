// The trials screen: every trial with its condition, herders, outcome and a replay link.

import { esc } from "../html";
import type { TrialSummary } from "../protocol";

/** The trials table, as HTML. */
export function trialsTable(ts: TrialSummary[]): string {
  return `<table class="trials"><tr><th>trial</th><th>room</th><th>condition</th><th>herders</th><th>outcome</th><th>duration</th><th></th></tr>
      ${ts.map((t) => `<tr><td>${t.trial_id}</td><td>${t.room_id}</td><td>${esc(t.condition_source)} #${t.condition_trial_id}</td><td>${esc(t.herders.join(", "))}</td><td>${esc(t.outcome)}</td>
        <td>${t.duration_s === null ? "" : t.duration_s.toFixed(1) + " s"}</td><td>${t.outcome === "running" ? "" : `<a href="/admin/replay/${t.trial_id}">replay</a>`}</td></tr>`).join("")}</table>`;
}
