// The one HTML-escaping helper of the web client: every text from the server or a
// participant that goes into `innerHTML` passes through `esc` (admin screens, the
// participant's pages, the game's HUD).

const ENTITIES: Record<string, string> = { "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" };

/** `s` as HTML text, safe in element content and in quoted attribute values; nothing
 * (null, undefined) is the empty string. */
export function esc(s: string | number | boolean | null | undefined): string {
  return s === null || s === undefined ? "" : String(s).replace(/[&<>"']/g, (c) => ENTITIES[c]);
}
