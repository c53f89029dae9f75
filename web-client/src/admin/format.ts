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
