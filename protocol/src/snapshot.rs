//! [`ServerMsg::Snapshot`] as a binary frame: the one message sent 50 times a second to
//! every client. As JSON it was ~900 bytes for two herders and five cows, and encoding it
//! was a third of a room's tick on the server (`perf` at 500 rooms, docs/scale.md); as
//! binary it is 297 bytes (two herders, five cows) and a copy. Every number keeps its exact value (f64), so a
//! decoded snapshot equals the one encoded.
//!
//! Layout, little-endian (offsets in bytes):
//!
//! | at | size | field |
//! |---|---|---|
//! | 0 | u8 | [`SNAPSHOT_FRAME`] (the frame kind; JSON text frames start with `{`) |
//! | 1 | u8 | phase, as its index in [`PHASES`] |
//! | 2 | u8 | seats (length of `acks`, `queued` and `leads_us`) |
//! | 3 | u8 | herders |
//! | 4 | u8 | targets |
//! | 5 | u8 | 1 when `phase_left_s` is present, else 0 |
//! | 6 | u16 | 0 |
//! | 8 | f64 | tick |
//! | 16 | f64 | phase_left_s (0 when absent) |
//! | 24 | u32 | trial_index |
//! | 28 | seats × (u32 ack, u32 queued, i32 lead_us) | |
//! | … | herders × 5 f64 (x, y, heading, vx, vy) | |
//! | … | targets × (4 f64 x, y, vx, vy; u8 contained) | |
//!
//! The browser's decoder is generated from these constants ([`typescript`]), and a
//! golden file written by this crate's tests is decoded by the web client's tests.

#[cfg(test)]
use crate::NO_LEAD;
use crate::{DecodeError, HerderState, Phase, ServerMsg, TargetState};

/// The first byte of a binary snapshot frame.
pub const SNAPSHOT_FRAME: u8 = 1;
/// Bytes before the seats.
pub const HEADER_BYTES: usize = 28;
/// Bytes per seat (ack, queued, lead_us).
pub const SEAT_BYTES: usize = 12;
/// Bytes per herder.
pub const HERDER_BYTES: usize = 40;
/// Bytes per target.
pub const TARGET_BYTES: usize = 33;
/// Phases by their wire index.
pub const PHASES: [Phase; 6] =
    [Phase::Lobby, Phase::Countdown, Phase::Running, Phase::Paused, Phase::InterTrial, Phase::Finished];

fn phase_index(p: Phase) -> u8 {
    PHASES.iter().position(|q| *q == p).expect("every phase is in PHASES") as u8
}

/// Encodes a snapshot. `None` for any other message, or one with more than 255 seats,
/// herders or targets (none exists: conditions hold at most a handful).
pub(crate) fn encode(msg: &ServerMsg) -> Option<Vec<u8>> {
    let ServerMsg::Snapshot { tick, phase, trial_index, acks, queued, leads_us, herders, targets, phase_left_s } = msg else {
        return None;
    };
    if acks.len() != queued.len()
        || acks.len() != leads_us.len()
        || acks.len() > 255
        || herders.len() > 255
        || targets.len() > 255
    {
        return None;
    }
    let mut b =
        Vec::with_capacity(HEADER_BYTES + acks.len() * SEAT_BYTES + herders.len() * HERDER_BYTES + targets.len() * TARGET_BYTES);
    b.extend_from_slice(&[
        SNAPSHOT_FRAME,
        phase_index(*phase),
        acks.len() as u8,
        herders.len() as u8,
        targets.len() as u8,
        phase_left_s.is_some() as u8,
        0,
        0,
    ]);
    b.extend_from_slice(&(*tick as f64).to_le_bytes());
    b.extend_from_slice(&phase_left_s.unwrap_or(0.0).to_le_bytes());
    b.extend_from_slice(&trial_index.to_le_bytes());
    for ((a, q), l) in acks.iter().zip(queued).zip(leads_us) {
        b.extend_from_slice(&a.to_le_bytes());
        b.extend_from_slice(&q.to_le_bytes());
        b.extend_from_slice(&l.to_le_bytes());
    }
    for h in herders {
        for v in [h.x, h.y, h.heading, h.vx, h.vy] {
            b.extend_from_slice(&v.to_le_bytes());
        }
    }
    for t in targets {
        for v in [t.x, t.y, t.vx, t.vy] {
            b.extend_from_slice(&v.to_le_bytes());
        }
        b.push(t.contained as u8);
    }
    Some(b)
}

/// Reads fixed-size little-endian fields from a frame, refusing to run past its end.
struct Reader<'a>(&'a [u8]);

impl Reader<'_> {
    fn take<const N: usize>(&mut self) -> Result<[u8; N], DecodeError> {
        let (head, rest) = self.0.split_at_checked(N).ok_or_else(|| malformed("the frame ends early"))?;
        self.0 = rest;
        Ok(head.try_into().expect("split at N"))
    }
    fn u8(&mut self) -> Result<u8, DecodeError> {
        Ok(self.take::<1>()?[0])
    }
    fn u32(&mut self) -> Result<u32, DecodeError> {
        Ok(u32::from_le_bytes(self.take()?))
    }
    fn i32(&mut self) -> Result<i32, DecodeError> {
        Ok(i32::from_le_bytes(self.take()?))
    }
    fn f64(&mut self) -> Result<f64, DecodeError> {
        Ok(f64::from_le_bytes(self.take()?))
    }
}

fn malformed(why: &str) -> DecodeError {
    DecodeError::Malformed(format!("binary snapshot: {why}"))
}

/// Decodes a binary frame (clients, bots, tests).
pub(crate) fn decode(bytes: &[u8]) -> Result<ServerMsg, DecodeError> {
    let mut r = Reader(bytes);
    if r.u8()? != SNAPSHOT_FRAME {
        return Err(malformed("unknown frame kind"));
    }
    let phase = *PHASES.get(r.u8()? as usize).ok_or_else(|| malformed("unknown phase"))?;
    let (seats, n_herders, n_targets, has_left) = (r.u8()?, r.u8()?, r.u8()?, r.u8()?);
    r.take::<2>()?;
    let want = HEADER_BYTES + seats as usize * SEAT_BYTES + n_herders as usize * HERDER_BYTES + n_targets as usize * TARGET_BYTES;
    if bytes.len() != want {
        return Err(malformed(&format!("{} bytes where its counts say {want}", bytes.len())));
    }
    let tick = r.f64()?;
    if !(tick >= 0.0 && tick.fract() == 0.0 && tick < 2f64.powi(53)) {
        return Err(malformed("tick is not a whole number"));
    }
    let left = r.f64()?;
    let trial_index = r.u32()?;
    let mut acks = Vec::with_capacity(seats as usize);
    let mut queued = Vec::with_capacity(seats as usize);
    let mut leads_us = Vec::with_capacity(seats as usize);
    for _ in 0..seats {
        acks.push(r.u32()?);
        queued.push(r.u32()?);
        leads_us.push(r.i32()?);
    }
    let mut herders = Vec::with_capacity(n_herders as usize);
    for _ in 0..n_herders {
        herders.push(HerderState { x: r.f64()?, y: r.f64()?, heading: r.f64()?, vx: r.f64()?, vy: r.f64()? });
    }
    let mut targets = Vec::with_capacity(n_targets as usize);
    for _ in 0..n_targets {
        let (x, y, vx, vy) = (r.f64()?, r.f64()?, r.f64()?, r.f64()?);
        targets.push(TargetState { x, y, vx, vy, contained: r.u8()? != 0 });
    }
    Ok(ServerMsg::Snapshot {
        tick: tick as u64,
        phase,
        trial_index,
        acks,
        queued,
        leads_us,
        herders,
        targets,
        phase_left_s: (has_left != 0).then_some(left),
    })
}

/// The browser's decoder, generated from the layout above (into `protocol/index.ts`).
pub(crate) fn typescript() -> String {
    let phases: Vec<String> = PHASES.iter().map(|p| serde_json::to_string(p).expect("phases serialise")).collect();
    format!(
        r#"/** The first byte of a binary snapshot frame (JSON text frames start with `{{`). */
export const SNAPSHOT_FRAME = {SNAPSHOT_FRAME};
const SNAPSHOT_PHASES: Phase[] = [{phases}];

/** Decodes a binary `snapshot` frame (see the layout in `protocol/src/snapshot.rs`). */
export function decodeSnapshot(buf: ArrayBuffer): ServerMsg & {{ type: "snapshot" }} {{
  const d = new DataView(buf);
  if (d.byteLength < {HEADER_BYTES} || d.getUint8(0) !== SNAPSHOT_FRAME) throw new Error("not a snapshot frame");
  const phase = SNAPSHOT_PHASES[d.getUint8(1)];
  const seats = d.getUint8(2), nHerders = d.getUint8(3), nTargets = d.getUint8(4);
  if (phase === undefined || d.byteLength !== {HEADER_BYTES} + seats * {SEAT_BYTES} + nHerders * {HERDER_BYTES} + nTargets * {TARGET_BYTES}) {{
    throw new Error("malformed snapshot frame");
  }}
  const f = (at: number) => d.getFloat64(at, true);
  const acks: number[] = [], queued: number[] = [], leads_us: number[] = [];
  let at = {HEADER_BYTES};
  for (let i = 0; i < seats; i++, at += {SEAT_BYTES}) {{
    acks.push(d.getUint32(at, true));
    queued.push(d.getUint32(at + 4, true));
    leads_us.push(d.getInt32(at + 8, true));
  }}
  const herders: HerderState[] = [];
  for (let i = 0; i < nHerders; i++, at += {HERDER_BYTES}) {{
    herders.push({{ x: f(at), y: f(at + 8), heading: f(at + 16), vx: f(at + 24), vy: f(at + 32) }});
  }}
  const targets: TargetState[] = [];
  for (let i = 0; i < nTargets; i++, at += {TARGET_BYTES}) {{
    targets.push({{ x: f(at), y: f(at + 8), vx: f(at + 16), vy: f(at + 24), contained: d.getUint8(at + 32) !== 0 }});
  }}
  return {{
    type: "snapshot",
    tick: f(8),
    phase,
    trial_index: d.getUint32(24, true),
    acks,
    queued,
    leads_us,
    herders,
    targets,
    phase_left_s: d.getUint8(5) ? f(16) : null,
  }};
}}

/** Decodes any server frame: JSON text, or a binary snapshot. */
export function decodeServerFrame(data: string | ArrayBuffer): ServerMsg {{
  return typeof data === "string" ? (JSON.parse(data) as ServerMsg) : decodeSnapshot(data);
}}
"#,
        phases = phases.join(", ")
    )
}

/// Snapshots that exercise every field (the tests' and the golden file's).
#[cfg(test)]
pub(crate) fn tests_samples() -> Vec<ServerMsg> {
    let h = |k: f64| HerderState { x: -12.345678901 * k, y: 0.1 + k, heading: -3.0 / (k + 1.0), vx: 1e-9, vy: -2.5 };
    let t = |k: f64, c| TargetState { x: 41.0 - k / 7.0, y: -33.3 * k, vx: 0.0, vy: -0.0, contained: c };
    vec![
        ServerMsg::Snapshot {
            tick: 123_456,
            phase: Phase::Running,
            trial_index: 17,
            acks: vec![4_000_000_000, 0],
            queued: vec![2, 0],
            leads_us: vec![-1_234, NO_LEAD],
            herders: vec![h(1.0), h(2.0)],
            targets: (0..5).map(|k| t(k as f64, k % 2 == 0)).collect(),
            phase_left_s: None,
        },
        ServerMsg::Snapshot {
            tick: 0,
            phase: Phase::Countdown,
            trial_index: 0,
            acks: vec![0],
            queued: vec![0],
            leads_us: vec![19_876],
            herders: vec![h(0.5)],
            targets: vec![],
            phase_left_s: Some(2.98),
        },
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn samples() -> Vec<ServerMsg> {
        tests_samples()
    }

    #[test]
    fn snapshots_round_trip_exactly() {
        for m in samples() {
            let b = encode(&m).unwrap();
            assert_eq!(decode(&b).unwrap(), m);
        }
        // Two herders and five cows: the size the module's doc states.
        assert_eq!(encode(&samples()[0]).unwrap().len(), 297);
        assert_eq!(encode(&ServerMsg::Ping { server_time_ms: 1.0, last_rtt_ms: None }), None);
    }

    #[test]
    fn broken_frames_are_refused() {
        let good = encode(&samples()[0]).unwrap();
        for n in 0..good.len() {
            assert!(decode(&good[..n]).is_err(), "a frame cut at {n} bytes decoded");
        }
        let mut long = good.clone();
        long.push(0);
        assert!(decode(&long).is_err());
        let mut kind = good.clone();
        kind[0] = b'{';
        assert!(decode(&kind).is_err());
        let mut phase = good.clone();
        phase[1] = 6;
        assert!(decode(&phase).is_err());
        let mut tick = good.clone();
        tick[8..16].copy_from_slice(&f64::NAN.to_le_bytes());
        assert!(decode(&tick).is_err());
        assert!(decode(&[]).is_err());
    }
}
