// The learned co-herders screen: the shipped ONNX policies with what their cards say
// (training, scores beside SCA and beside themselves, how often they decide) and their
// measured decision time.

import { esc } from "../html";
import type { ModelView } from "../protocol";
import { pct, secs } from "./format";

/** The models table, as HTML. */
export function modelsTable(models: ModelView[]): string {
  return `<table class="models"><tr><th>policy</th><th>trained</th><th>steps</th><th>beside SCA: success / median</th><th>beside itself</th><th>SCA agreement</th><th>decides</th><th>decision p99</th><th>SHA-256</th></tr>
    ${models.map((m) => {
      const { training_mode, training_steps, partner_sca: sca, partner_self: self } = m.summary;
      return `<tr><td><code>${esc(m.policy)}</code></td><td>${esc(training_mode)}</td><td>${training_steps === null ? "–" : training_steps.toLocaleString()}</td>
      <td>${pct(sca?.success_rate)} / ${secs(sca?.median_completion_s)}</td><td>${pct(self?.success_rate)} / ${secs(self?.median_completion_s)}</td><td>${pct(sca?.sca_agreement)}</td>
      <td>${m.decision_period_s === null ? "every 0.25 s tick" : `at events, keep-or-switch every ${m.decision_period_s} s`}</td><td>${m.decision_us.p99.toFixed(0)} µs</td><td><code>${esc(m.sha256.slice(0, 12))}</code></td></tr>`;
    }).join("")}</table>`;
}
