// The movement keys by position (KeyboardEvent.code: where W, A, S, D are on a QWERTY
// keyboard), and what they are called on this participant's keyboard: Z Q S D on AZERTY.
// Names come from navigator.keyboard.getLayoutMap() where the browser has it, and from
// the keys the participant presses (e.key of a KeyW press) everywhere.

export const MOVE_CODES = ["KeyW", "KeyA", "KeyS", "KeyD"] as const;
export type MoveCode = (typeof MOVE_CODES)[number];

const QWERTY: Record<MoveCode, string> = { KeyW: "W", KeyA: "A", KeyS: "S", KeyD: "D" };
const labels: Record<MoveCode, string> = { ...QWERTY };
/** Whether the layout map or a key press has told us the names (not the QWERTY guess). */
let known = false;
let loading: Promise<void> | null = null;

interface LayoutMap { get(code: string): string | undefined }
interface KeyboardApi { getLayoutMap?: () => Promise<LayoutMap> }

/** Reads the layout once (where the browser can tell). */
export function loadKeyLabels(): Promise<void> {
  loading ??= (async () => {
    const kb = (navigator as unknown as { keyboard?: KeyboardApi }).keyboard;
    if (!kb?.getLayoutMap) return;
    try {
      const map = await kb.getLayoutMap();
      for (const c of MOVE_CODES) {
        const k = map.get(c);
        if (k && k.length === 1) {
          labels[c] = k.toUpperCase();
          known = true;
        }
      }
    } catch {
      // Not allowed here (an iframe, a policy): the key presses will tell.
    }
  })();
  return loading;
}

/** A key press names its key on this layout. */
export function learnKey(e: KeyboardEvent): void {
  const c = e.code as MoveCode;
  if (c in labels && e.key && e.key.length === 1 && /\p{L}/u.test(e.key)) {
    labels[c] = e.key.toUpperCase();
    known = true;
  }
}

/** The layout's name as the movement keys tell it (for the attention report): `qwerty`
 * (QWERTZ too: its W A S D are QWERTY's), `azerty`, `dvorak`, `jcuken`, `other`, or
 * `unknown` before the layout map or a key press has said. */
export function layoutName(): string {
  if (!known) return "unknown";
  const k = MOVE_CODES.map((c) => labels[c]).join("");
  return ({ WASD: "qwerty", ZQSD: "azerty", ",AOE": "dvorak", "ЦФЫВ": "jcuken" } as Record<string, string>)[k] ?? "other";
}

export function keyLabel(code: MoveCode): string {
  return labels[code];
}

/** "W A S D", or "Z Q S D" on AZERTY. */
export function keysText(): string {
  return MOVE_CODES.map((c) => labels[c]).join(" ");
}

/** Whether this keyboard names the keys otherwise than QWERTY does. */
export function notQwerty(): boolean {
  return MOVE_CODES.some((c) => labels[c] !== QWERTY[c]);
}

/** Fills `{keys}` and `{key_forward}`, `{key_left}`, `{key_back}`, `{key_right}`. */
export function fillKeys(s: string): string {
  return s
    .replaceAll("{keys}", keysText())
    .replaceAll("{key_forward}", labels.KeyW)
    .replaceAll("{key_left}", labels.KeyA)
    .replaceAll("{key_back}", labels.KeyS)
    .replaceAll("{key_right}", labels.KeyD);
}
