// Small pieces the admin screens share: moments, links with a copy button, numbers.

import { esc } from "../html";

/** A moment as date, time and time zone, in the admin's locale ("15 Dec 2026, 14:05 CET"):
 * unix seconds or an RFC 3339 string. */
export function when(t: number | string | null | undefined): string {
  if (t === null || t === undefined || t === "") return "";
  const d = typeof t === "number" ? new Date(t * 1000) : new Date(t);
  if (Number.isNaN(d.getTime())) return String(t);
  return d.toLocaleString(undefined, { year: "numeric", month: "short", day: "numeric", hour: "2-digit", minute: "2-digit", timeZoneName: "short" });
}

/** A link with a copy button. */
export function copyable(url: string, cls = ""): string {
  return `<code class="${esc(cls)}">${esc(url)}</code><button type="button" class="copy-link" data-copy="${esc(url)}">copy</button>`;
}

/** Wires the copy buttons of `root`. */
export function wireCopy(root: ParentNode): void {
  root.querySelectorAll<HTMLButtonElement>("button.copy-link").forEach((b) => (b.onclick = async () => {
    try {
      await navigator.clipboard.writeText(b.dataset.copy ?? "");
      b.textContent = "copied";
    } catch {
      // No clipboard here (an http page elsewhere than localhost): select the text instead.
      const code = b.previousElementSibling;
      if (code) window.getSelection()?.selectAllChildren(code);
      b.textContent = "press Ctrl+C";
    }
    setTimeout(() => (b.textContent = "copy"), 2000);
  }));
}

/** A share as a percentage, or a dash. */
export const pct = (v: number | null | undefined) => (typeof v === "number" ? `${(v * 100).toFixed(0)} %` : "–");
/** Seconds with one decimal, or a dash. */
export const secs = (v: number | null | undefined) => (typeof v === "number" ? `${v.toFixed(1)} s` : "–");

/** Bytes as a person reads them: "812 KiB", "3.4 GiB". */
export function bytes(n: number): string {
  const units = ["B", "KiB", "MiB", "GiB", "TiB"];
  let v = n, u = 0;
  while (Math.abs(v) >= 1024 && u < units.length - 1) { v /= 1024; u++; }
  return `${u === 0 || v >= 100 ? Math.round(v) : v.toFixed(1)} ${units[u]}`;
}

/** The database and its disk, one line; in red (class `disk-low`) under the threshold. */
export function diskLine(s: { db_bytes: number; disk_free_bytes: number | null; db_growth_bytes_per_hour: number | null; min_free_disk_bytes: number; disk_low: boolean }): string {
  const growth = s.db_growth_bytes_per_hour === null ? "measuring its growth" : `growing ${bytes(Math.max(0, s.db_growth_bytes_per_hour))} an hour`;
  const free = s.disk_free_bytes === null ? "free space unknown" : `${bytes(s.disk_free_bytes)} free on its disk`;
  const days = s.disk_free_bytes !== null && s.db_growth_bytes_per_hour !== null && s.db_growth_bytes_per_hour > 0
    ? ` (about ${Math.floor(s.disk_free_bytes / s.db_growth_bytes_per_hour / 24)} days at this rate)` : "";
  const warn = s.disk_low ? ` — <strong>under the ${esc(bytes(s.min_free_disk_bytes))} warning threshold: free space or move the database soon; a full disk ends rooms</strong>` : "";
  return `<span class="${s.disk_low ? "disk-low" : ""}">Database ${esc(bytes(s.db_bytes))}, ${esc(growth)}; ${esc(free)}${esc(days)}${warn}</span>`;
}
