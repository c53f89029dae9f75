//! The compact encoding of a run of logged ticks (one `tick_chunks.data` BLOB).
//!
//! Only `db/store.rs` uses it: the store is the one place that knows the log's layout.
//!
//! A chunk holds consecutive ticks of one trial that share a shape (the same numbers of
//! herders and TAs, and either all or none with a recorded time). Numbers are fixed point
//! at [`SCALE`]: positions to 1 mm, headings to 0.001 rad, velocities to 1 mm/s. Stored
//! column by column (every tick's x of herder 0, then its y, ...) as zig-zag LEB128
//! varints: positions as second differences (the change of the step: near zero for a
//! moving agent), headings and velocities as first differences, the ticks as steps after
//! the first, held keys and the AA's target as `value + 1` (0: none), containment as one
//! byte each, recorded times as the exact f64. The bytes are then deflated when that is
//! smaller. The first byte says which: [`RAW`] or [`DEFLATE`].
//!
//! A value that is not finite (never produced by the simulator) is stored as a sentinel and
//! read back as NaN.

use super::{HerderRow, TargetRow, TickRecord};
use std::io::{Read, Write};

/// Fixed-point scale of every position (m), heading (rad) and velocity (m/s).
pub const SCALE: f64 = 1000.0;
/// Format byte: the varint columns as they are.
pub const RAW: u8 = 1;
/// Format byte: the varint columns, deflated (RFC 1951).
pub const DEFLATE: u8 = 2;
/// The most ticks one chunk holds (import and conversion cut runs at this; the live
/// writer's chunks are one batch, a few hundred milliseconds of ticks).
pub const MAX_TICKS: usize = 250;
/// Bytes of raw columns one chunk may expand to when read (a bound checked before
/// inflating: a damaged or hostile BLOB cannot make the reader allocate without limit).
const MAX_RAW_BYTES: u64 = 4 << 20;
/// Stands for a value that is not finite.
const NOT_FINITE: i64 = i64::MIN;

/// Whether two ticks can share a chunk.
fn same_shape(a: &TickRecord, b: &TickRecord) -> bool {
    a.trial_id == b.trial_id
        && a.herders.len() == b.herders.len()
        && a.targets.len() == b.targets.len()
        && a.time_s.is_some() == b.time_s.is_some()
        && b.tick > a.tick
}

/// Cuts `ticks` (in tick order per trial) into the runs that chunks hold: consecutive
/// ticks of one shape, at most [`MAX_TICKS`] each.
pub fn runs<'a>(ticks: &'a [&'a TickRecord]) -> Vec<&'a [&'a TickRecord]> {
    let mut out = Vec::new();
    let mut start = 0;
    for i in 1..=ticks.len() {
        if i == ticks.len() || i - start == MAX_TICKS || !same_shape(ticks[i - 1], ticks[i]) {
            if i > start {
                out.push(&ticks[start..i]);
            }
            start = i;
        }
    }
    out
}

fn fixed(v: f64) -> i64 {
    if v.is_finite() { (v * SCALE).round() as i64 } else { NOT_FINITE }
}

fn float(q: i64) -> f64 {
    if q == NOT_FINITE { f64::NAN } else { q as f64 / SCALE }
}

fn put(buf: &mut Vec<u8>, mut v: u64) {
    loop {
        let b = (v & 0x7f) as u8;
        v >>= 7;
        if v == 0 {
            buf.push(b);
            return;
        }
        buf.push(b | 0x80);
    }
}

fn put_signed(buf: &mut Vec<u8>, v: i64) {
    put(buf, ((v << 1) ^ (v >> 63)) as u64);
}

/// A column of fixed-point values as differences of order `order` (1 or 2).
fn put_column(buf: &mut Vec<u8>, values: impl Iterator<Item = i64>, order: u8) {
    let (mut prev, mut step) = (0i64, 0i64);
    for v in values {
        let d = v.wrapping_sub(prev);
        if order == 2 {
            put_signed(buf, d.wrapping_sub(step));
        } else {
            put_signed(buf, d);
        }
        step = d;
        prev = v;
    }
}

/// Encodes one run (see [`runs`]): every tick of the same trial and shape, ticks rising.
pub fn encode(run: &[&TickRecord]) -> Vec<u8> {
    debug_assert!(!run.is_empty() && run.windows(2).all(|w| same_shape(w[0], w[1])));
    let (nh, nt) = (run[0].herders.len(), run[0].targets.len());
    let has_time = run[0].time_s.is_some();
    let mut raw = Vec::with_capacity(run.len() * (nh * 9 + nt * 6 + 2) + 8);
    put(&mut raw, run.len() as u64);
    put(&mut raw, nh as u64);
    put(&mut raw, nt as u64);
    raw.push(has_time as u8);
    let mut prev = run[0].tick;
    put(&mut raw, prev);
    for t in &run[1..] {
        put(&mut raw, t.tick - prev);
        prev = t.tick;
    }
    if has_time {
        for t in run {
            raw.extend_from_slice(&t.time_s.unwrap_or(f64::NAN).to_le_bytes());
        }
    }
    for h in 0..nh {
        let col = |f: fn(&HerderRow) -> f64| run.iter().map(move |t| fixed(f(&t.herders[h])));
        put_column(&mut raw, col(|r| r.0), 2);
        put_column(&mut raw, col(|r| r.1), 2);
        put_column(&mut raw, col(|r| r.2), 1);
        put_column(&mut raw, col(|r| r.3), 1);
        put_column(&mut raw, col(|r| r.4), 1);
        for t in run {
            put(&mut raw, t.herders[h].5.map_or(0, |k| k as u64 + 1));
        }
        for t in run {
            put(&mut raw, t.herders[h].6.map_or(0, |k| k as u64 + 1));
        }
    }
    for g in 0..nt {
        let col = |f: fn(&TargetRow) -> f64| run.iter().map(move |t| fixed(f(&t.targets[g])));
        put_column(&mut raw, col(|r| r.0), 2);
        put_column(&mut raw, col(|r| r.1), 2);
        put_column(&mut raw, col(|r| r.2), 1);
        put_column(&mut raw, col(|r| r.3), 1);
        raw.extend(run.iter().map(|t| t.targets[g].4 as u8));
    }
    let mut z = flate2::write::DeflateEncoder::new(Vec::with_capacity(raw.len() / 2 + 16), flate2::Compression::fast());
    z.write_all(&raw).expect("writing to a Vec cannot fail");
    let deflated = z.finish().expect("writing to a Vec cannot fail");
    let mut out = Vec::with_capacity(1 + raw.len().min(deflated.len()));
    if deflated.len() < raw.len() {
        out.push(DEFLATE);
        out.extend_from_slice(&deflated);
    } else {
        out.push(RAW);
        out.extend_from_slice(&raw);
    }
    out
}

/// Reads the varint columns.
struct Reader<'a> {
    buf: &'a [u8],
    at: usize,
}

impl Reader<'_> {
    fn byte(&mut self) -> Result<u8, String> {
        let b = *self.buf.get(self.at).ok_or("the chunk ends early")?;
        self.at += 1;
        Ok(b)
    }

    fn get(&mut self) -> Result<u64, String> {
        let mut v = 0u64;
        for shift in (0..64).step_by(7) {
            let b = self.byte()?;
            v |= ((b & 0x7f) as u64) << shift;
            if b & 0x80 == 0 {
                return Ok(v);
            }
        }
        Err("a number in the chunk is too long".into())
    }

    fn signed(&mut self) -> Result<i64, String> {
        let v = self.get()?;
        Ok((v >> 1) as i64 ^ -((v & 1) as i64))
    }

    fn column(&mut self, n: usize, order: u8) -> Result<Vec<i64>, String> {
        let (mut prev, mut step) = (0i64, 0i64);
        (0..n)
            .map(|_| {
                let r = self.signed()?;
                let d = if order == 2 { r.wrapping_add(step) } else { r };
                prev = prev.wrapping_add(d);
                step = d;
                Ok(prev)
            })
            .collect()
    }

    fn small(&mut self, n: usize) -> Result<Vec<Option<u8>>, String> {
        (0..n)
            .map(|_| match self.get()? {
                0 => Ok(None),
                k @ 1..=256 => Ok(Some((k - 1) as u8)),
                k => Err(format!("a key or target value {k} is out of range")),
            })
            .collect()
    }
}

/// Decodes one chunk of `trial` into its ticks. `Err` says what is wrong with the BLOB.
pub fn decode(trial: i64, data: &[u8]) -> Result<Vec<TickRecord>, String> {
    let (&format, body) = data.split_first().ok_or("the chunk is empty")?;
    let inflated;
    let raw: &[u8] = match format {
        RAW => body,
        DEFLATE => {
            let mut out = Vec::new();
            let mut z = flate2::bufread::DeflateDecoder::new(body);
            (&mut z).take(MAX_RAW_BYTES + 1).read_to_end(&mut out).map_err(|e| format!("the chunk does not inflate: {e}"))?;
            if out.len() as u64 > MAX_RAW_BYTES {
                return Err(format!("the chunk inflates past {MAX_RAW_BYTES} bytes"));
            }
            if !z.into_inner().is_empty() {
                return Err("bytes after the end of the deflated chunk".into());
            }
            inflated = out;
            &inflated
        }
        f => return Err(format!("unknown chunk format {f}")),
    };
    let mut r = Reader { buf: raw, at: 0 };
    let n = r.get()? as usize;
    let nh = r.get()? as usize;
    let nt = r.get()? as usize;
    // Every tick takes at least one byte per column: a count beyond the bytes is damage.
    if n == 0 || n.saturating_mul(1 + nh * 7 + nt * 5) > raw.len() {
        return Err(format!("the chunk claims {n} ticks of {nh} herders and {nt} TAs in {} bytes", raw.len()));
    }
    let has_time = match r.byte()? {
        0 => false,
        1 => true,
        b => return Err(format!("bad time flag {b}")),
    };
    let mut ticks = Vec::with_capacity(n);
    let mut tick = r.get()?;
    ticks.push(tick);
    for _ in 1..n {
        tick = tick.checked_add(r.get()?).ok_or("a tick number overflows")?;
        ticks.push(tick);
    }
    let mut times = Vec::new();
    if has_time {
        for _ in 0..n {
            let bytes = raw.get(r.at..r.at + 8).ok_or("the chunk ends early")?;
            times.push(f64::from_le_bytes(bytes.try_into().expect("eight bytes")));
            r.at += 8;
        }
    }
    let mut out: Vec<TickRecord> = ticks
        .iter()
        .enumerate()
        .map(|(i, &tick)| TickRecord {
            trial_id: trial,
            tick,
            herders: Vec::with_capacity(nh),
            targets: Vec::with_capacity(nt),
            time_s: times.get(i).copied(),
        })
        .collect();
    for _ in 0..nh {
        let (x, y, h, vx, vy) = (r.column(n, 2)?, r.column(n, 2)?, r.column(n, 1)?, r.column(n, 1)?, r.column(n, 1)?);
        let (keys, target) = (r.small(n)?, r.small(n)?);
        for (i, t) in out.iter_mut().enumerate() {
            t.herders.push(HerderRow(float(x[i]), float(y[i]), float(h[i]), float(vx[i]), float(vy[i]), keys[i], target[i]));
        }
    }
    for _ in 0..nt {
        let (x, y, vx, vy) = (r.column(n, 2)?, r.column(n, 2)?, r.column(n, 1)?, r.column(n, 1)?);
        for (i, t) in out.iter_mut().enumerate() {
            let contained = match r.byte()? {
                0 => false,
                1 => true,
                b => return Err(format!("bad containment byte {b}")),
            };
            t.targets.push(TargetRow(float(x[i]), float(y[i]), float(vx[i]), float(vy[i]), contained));
        }
    }
    if r.at != raw.len() {
        return Err(format!("{} bytes left over at the end of the chunk", raw.len() - r.at));
    }
    Ok(out)
}

/// A value as the log keeps it: rounded to the fixed-point grid (for tests).
#[cfg(test)]
pub fn stored(v: f64) -> f64 {
    float(fixed(v))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tick(k: u64, time: Option<f64>) -> TickRecord {
        let t = k as f64 * 0.02;
        TickRecord {
            trial_id: 3,
            tick: k,
            herders: vec![
                HerderRow(1.0 + 3.0 * t, -2.0 * t, (0.3 * t).sin(), 3.0, -2.0, Some((k % 16) as u8), None),
                HerderRow(-40.0, 12.345_678, std::f64::consts::PI, 0.0, 0.0, None, Some((k % 4) as u8)),
            ],
            targets: vec![TargetRow(5.0 + t * t, 7.0, 2.0 * t, 0.0, k > 3), TargetRow(-0.0004, 1e5, -1.5, 0.25, false)],
            time_s: time,
        }
    }

    fn rounded(t: &TickRecord) -> TickRecord {
        let mut t = t.clone();
        for h in &mut t.herders {
            *h = HerderRow(stored(h.0), stored(h.1), stored(h.2), stored(h.3), stored(h.4), h.5, h.6);
        }
        for g in &mut t.targets {
            *g = TargetRow(stored(g.0), stored(g.1), stored(g.2), stored(g.3), g.4);
        }
        t
    }

    #[test]
    fn a_run_reads_back_at_the_stated_precision() {
        for time in [false, true] {
            let ticks: Vec<TickRecord> =
                [0u64, 1, 2, 3, 5, 6, 90].iter().map(|&k| tick(k, time.then_some(k as f64 / 3.0))).collect();
            let refs: Vec<&TickRecord> = ticks.iter().collect();
            let data = encode(&refs);
            let back = decode(3, &data).unwrap();
            assert_eq!(back, ticks.iter().map(rounded).collect::<Vec<_>>());
            for (a, b) in back.iter().zip(&ticks) {
                assert!((a.herders[0].0 - b.herders[0].0).abs() <= 0.0005 + 1e-12);
                assert_eq!(a.time_s, b.time_s, "recorded times are exact");
            }
        }
    }

    #[test]
    fn a_second_of_play_packs_into_a_few_bytes_per_agent_tick() {
        let ticks: Vec<TickRecord> = (0..50).map(|k| tick(k, None)).collect();
        let refs: Vec<&TickRecord> = ticks.iter().collect();
        let data = encode(&refs);
        let per_agent_tick = data.len() as f64 / (50.0 * 4.0);
        assert!(per_agent_tick < 4.0, "{per_agent_tick} B per agent-tick");
    }

    #[test]
    fn runs_break_at_shape_changes_and_at_the_chunk_size() {
        let mut ticks: Vec<TickRecord> = (0..600).map(|k| tick(k, None)).collect();
        ticks[300].targets.pop();
        ticks[400].time_s = Some(1.0);
        ticks[500].trial_id = 4;
        let refs: Vec<&TickRecord> = ticks.iter().collect();
        let lens: Vec<usize> = runs(&refs).iter().map(|r| r.len()).collect();
        assert_eq!(lens, vec![250, 50, 1, 99, 1, 99, 1, 99]);
    }

    #[test]
    fn damaged_chunks_are_refused_not_misread() {
        let ticks: Vec<TickRecord> = (0..20).map(|k| tick(k, None)).collect();
        let data = encode(&ticks.iter().collect::<Vec<_>>());
        assert!(decode(3, &[]).is_err());
        assert!(decode(3, &[9, 1, 2]).is_err());
        assert!(decode(3, &data[..data.len() - 3]).is_err());
        let mut extra = data.clone();
        extra.push(0);
        assert!(decode(3, &extra).is_err());
        // A bomb: a small BLOB that inflates to far more than a chunk can hold.
        let mut z = flate2::write::DeflateEncoder::new(Vec::new(), flate2::Compression::best());
        z.write_all(&vec![0u8; 64 << 20]).unwrap();
        let mut bomb = vec![DEFLATE];
        bomb.extend(z.finish().unwrap());
        assert!(bomb.len() < 1 << 20);
        assert!(decode(3, &bomb).unwrap_err().contains("inflates past"));
        // A count far beyond the bytes.
        let mut huge = vec![RAW];
        put(&mut huge, u32::MAX as u64);
        put(&mut huge, 2);
        put(&mut huge, 2);
        huge.push(0);
        assert!(decode(3, &huge).is_err());
    }

    #[test]
    fn values_that_are_not_finite_read_back_as_nan() {
        let mut t = tick(0, None);
        t.herders[0].3 = f64::INFINITY;
        let back = decode(3, &encode(&[&t])).unwrap();
        assert!(back[0].herders[0].3.is_nan());
        assert_eq!(back[0].herders[0].0, stored(t.herders[0].0));
    }
}
