// Every call of the admin app to /api/admin/*, each route with its generated types (one
// place says what each answers). Changes carry the session's CSRF token.

import type {
  AdminMe, AdminRoom, ApiError, EndRoom, LoggedOut, RoomMessage, LoginRequest, ModelView, NewSlot, NewStudy, ParticipantRow,
  PreviewPage, ServerStatus, SlotCreated, StudyCreated, StudyDetail, StudySummary, TrialReplay, TrialSummary,
} from "../protocol";

/** An answer: the route's data, or the server's refusal. */
export type Answer<T> = { ok: true; status: number; data: T } | { ok: false; status: number; error: ApiError };

let csrf = "";

async function call<T>(path: string, body?: unknown): Promise<Answer<T>> {
  const r = await fetch(`/api/admin/${path}`, body === undefined ? {} : {
    method: "POST", headers: { "content-type": "application/json", "x-csrf-token": csrf }, body: JSON.stringify(body),
  });
  const json: unknown = r.headers.get("content-type")?.includes("json") ? await r.json().catch(() => null) : null;
  // The route's type is the server's promise (generated from the struct it serialises).
  if (r.ok) return { ok: true, status: r.status, data: json as T };
  const error = (json as ApiError | null) ?? { error: `${r.status} ${r.statusText}` };
  return { ok: false, status: r.status, error };
}

export const adminApi = {
  me: async () => {
    const a = await call<AdminMe>("me");
    if (a.ok) csrf = a.data.csrf;
    return a;
  },
  login: async (req: LoginRequest) => {
    const a = await call<AdminMe>("login", req);
    if (a.ok) csrf = a.data.csrf;
    return a;
  },
  logout: () => call<LoggedOut>("logout", {}),
  studies: () => call<StudySummary[]>("studies"),
  study: (id: number) => call<StudyDetail>(`studies/${id}`),
  createStudy: (req: NewStudy) => call<StudyCreated>("studies", req),
  createSlot: (study: number, req: NewSlot) => call<SlotCreated>(`studies/${study}/slots`, req),
  preview: (study: number, lang?: string) => call<PreviewPage[]>(`studies/${study}/preview${lang ? `?lang=${encodeURIComponent(lang)}` : ""}`),
  rooms: () => call<AdminRoom[]>("rooms"),
  endRoom: (room: number, req: EndRoom) => call<null>(`rooms/${room}/end`, req),
  messageRoom: (room: number, req: RoomMessage) => call<null>(`rooms/${room}/message`, req),
  status: () => call<ServerStatus>("status"),
  participants: () => call<ParticipantRow[]>("participants"),
  trials: () => call<TrialSummary[]>("trials"),
  trial: (id: number) => call<TrialReplay>(`trials/${id}`),
  models: () => call<ModelView[]>("models"),
};

/** The data of a good answer, else nothing (the screen shows what it has). */
export function dataOr<T>(a: Answer<T>, fallback: T): T {
  return a.ok ? a.data : fallback;
}
