// Off-screen cow markers (a study's block option `cow_markers`, off by default: the thesis
// showed nothing of what was out of view): an arrow at the edge of the screen for each cow
// not in view and not yet in the zone, pointing the way to turn. Pure: the caller projects.

/** A cow as the camera sees it: normalised device coordinates (−1..1 inside the view, y up)
 * when in front of the eye, and whether it is behind (then only `x`'s sign is meaningful:
 * which way to turn). */
export interface Seen { x: number; y: number; behind: boolean }

/** Where an out-of-view cow's marker goes: `left` and `top` as fractions of the view (0..1),
 * `angle` the arrow's direction in radians clockwise from up. */
export interface Marker { left: number; top: number; angle: number }

/** The marker for a cow seen at `s`, or null when it is in view. `inset`: how far inside
 * the edge, as a fraction of the half-view. */
export function edgeMarker(s: Seen, inset = 0.06): Marker | null {
  if (!s.behind && Math.abs(s.x) <= 1 && Math.abs(s.y) <= 1) return null;
  // Behind the eye: at the side to turn to, half-way up.
  let dx = s.behind ? (s.x < 0 ? -1 : 1) : s.x;
  let dy = s.behind ? 0 : s.y;
  const m = Math.max(Math.abs(dx), Math.abs(dy));
  dx = (dx / m) * (1 - inset);
  dy = (dy / m) * (1 - inset);
  return { left: (dx + 1) / 2, top: (1 - dy) / 2, angle: Math.atan2(dx, dy) };
}
