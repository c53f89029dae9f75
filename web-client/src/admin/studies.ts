// The studies screen: each study with its links, slots, assignments and a preview of
// every page its participants see; new studies (a shipped design or a TOML file) and
// slots.

import { renderPage } from "../flow";
import { esc } from "../html";
import type { Assignment, StudyDetail, StudySummary } from "../protocol";
import { adminApi } from "./api";
import { copyable, when, wireCopy } from "./format";

/** The study designs shipped with the server (`studies/`). */
export const SHIPPED_STUDIES = ["human-aa.toml", "demo.toml", "human-human.toml", "multi-target.toml", "single-target.toml"];

const aaName = (d: StudyDetail, a: Assignment) => esc(a.aa_condition === null ? "–" : d.aa_conditions[a.aa_condition]?.name ?? "–");

/** One study, as HTML (`origin`: where its links point). */
export function studyHtml(s: StudySummary, d: StudyDetail, origin: string): string {
  const id = s.study_id;
  const exp = (format: string, label: string) => `<a href="/api/admin/export?format=${format}&amp;study=${id}">${label}</a>`;
  const slots = d.slots.map((sl) => `${copyable(origin + sl.link, "slot-link")} (capacity ${sl.capacity}, ${esc(when(sl.starts_at))} to ${esc(when(sl.ends_at))})`).join("<br>") || "none";
  const next = d.upcoming.slice(0, 3).map((u) => `session ${u.session}: AA ${aaName(d, u)}${u.swap ? ", swapped" : ""}`).join("; ");
  const rows = d.assignments.map((g) => {
    const a = g.assignment;
    return `<tr><td>${g.session}</td><td>${g.participant_id}</td><td>${esc(g.step)}</td><td>${a ? aaName(d, a) : "–"}</td><td>${a ? a.swap : ""}</td><td>${a ? a.blocks.map(([, ids]) => esc(ids.join(" "))).join(" | ") : ""}</td></tr>`;
  }).join("");
  return `
      <div class="study" data-study="${id}"><h3>${esc(s.name)} <small>#${id} · ${s.participants} participants</small></h3>
      <p>Study link: ${copyable(origin + s.link, "study-link")} · export this study: ${exp("tidy", "tidy")} · ${exp("parquet", "Parquet")} · ${exp("unity", "Unity")}</p>
      <p>Slots: ${slots}</p>
      <p class="small">Created ${esc(when(s.created_at))}. Redirects at the end apply to Prolific participants only; lab-link participants see their code.</p>
      <details class="preview"><summary>Preview every page</summary><div class="preview-tabs"></div><div class="preview-frame"></div></details>
      <p><label>capacity <input type="number" class="cap" value="2" min="1"></label> <label>minutes <input type="number" class="mins" value="60" min="1"></label>
      <button class="add-slot">Schedule a slot (now)</button></p>
      <details><summary>Assignments (${d.assignments.length} given; next: ${next})</summary>
      <table><tr><th>session</th><th>participant</th><th>step</th><th>AA condition</th><th>swap</th><th>orders</th></tr>
      ${rows}</table></details></div>`;
}

/** A study's pages as its participants see them, one at a time. */
async function preview(div: HTMLElement, id: number, lang?: string): Promise<void> {
  const r = await adminApi.preview(id, lang);
  const tabs = div.querySelector(".preview-tabs") as HTMLElement;
  const frame = div.querySelector(".preview-frame") as HTMLElement;
  if (!r.ok) {
    frame.textContent = r.error.error || "no preview";
    return;
  }
  const pages = r.data;
  const first = pages[0]?.view;
  const langs = first?.languages ?? [];
  tabs.innerHTML = (langs.length > 1 ? `<select class="preview-lang">${langs.map((l) => `<option${l === first?.language ? " selected" : ""}>${esc(l)}</option>`).join("")}</select> ` : "")
    + pages.map((p, i) => `<button type="button" data-i="${i}">${esc(p.page)}</button>`).join("");
  const show = (i: number) => {
    tabs.querySelectorAll("button").forEach((b) => b.classList.toggle("on", b.dataset.i === String(i)));
    renderPage(frame, pages[i].view, true);
  };
  tabs.querySelectorAll<HTMLButtonElement>("button").forEach((b) => (b.onclick = () => show(Number(b.dataset.i))));
  const sel = tabs.querySelector<HTMLSelectElement>(".preview-lang");
  if (sel) sel.onchange = () => void preview(div, id, sel.value);
  if (pages.length) show(0);
}

/** Loads and shows every study into `root`, and wires their controls. */
export async function loadStudies(root: HTMLElement): Promise<void> {
  const r = await adminApi.studies();
  const list = r.ok ? r.data : [];
  const rows = await Promise.all(list.map(async (s) => ({ s, d: await adminApi.study(s.study_id) })));
  root.innerHTML = rows.map(({ s, d }) => (d.ok ? studyHtml(s, d.data, location.origin)
    : `<div class="study"><h3>${esc(s.name)} <small>#${s.study_id}</small></h3><p class="error">${esc(d.error.error)}</p></div>`)).join("");
  wireCopy(root);
  root.querySelectorAll<HTMLDetailsElement>("details.preview").forEach((det) => det.addEventListener("toggle", () => {
    const div = det.closest(".study") as HTMLElement;
    if (det.open && !det.dataset.loaded) {
      det.dataset.loaded = "1";
      void preview(det, Number(div.dataset.study));
    }
  }));
  root.querySelectorAll<HTMLButtonElement>(".add-slot").forEach((b) => (b.onclick = async () => {
    const div = b.closest(".study") as HTMLElement;
    const capacity = Number((div.querySelector(".cap") as HTMLInputElement).value);
    const mins = Number((div.querySelector(".mins") as HTMLInputElement).value);
    const made = await adminApi.createSlot(Number(div.dataset.study), { capacity, duration_s: mins * 60 });
    if (!made.ok) alert(made.error.error);
    await loadStudies(root);
  }));
}
