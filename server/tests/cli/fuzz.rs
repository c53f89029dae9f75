//! Property tests over what a client controls: the protocol decoder (any text, and
//! mutations of valid messages) and the room's input path (decoded inputs applied to a
//! running world and stepped). Nothing may panic, and the world stays finite.
//!
//! Bounded in the normal run (a few seconds); `FUZZ_CASES=1000000` for a long run.

use corral_protocol::{ClientMsg, MAX_CLIENT_FRAME_BYTES};
use corral_server::runtime::inputs::{PRESUMED_TICKS_MAX, SeatInputs};
use corral_server::runtime::room::queue_input;
use corral_sim::{Controller, HerderSetup, HumanInput, TrialSetup, World, WorldParams};
use proptest::prelude::*;
use std::sync::atomic::{AtomicU64, Ordering};

fn cases(default: u32) -> u32 {
    std::env::var("FUZZ_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

static DECODED: AtomicU64 = AtomicU64::new(0);
static APPLIED: AtomicU64 = AtomicU64::new(0);

/// Valid messages, then cut, spliced and re-typed: what a broken or hostile client sends.
fn message_like() -> impl Strategy<Value = String> {
    let valid = prop_oneof![
        (any::<u32>(), any::<u8>(), any::<f64>()).prop_map(|(seq, keys, yaw)| ClientMsg::Input { seq, keys, yaw }.encode()),
        ("[ -~]{0,40}", "[ -~]{0,40}").prop_map(|(version, token)| ClientMsg::Hello { version, token }.encode()),
        (any::<f64>(), any::<f64>()).prop_map(|(s, c)| ClientMsg::Pong { server_time_ms: s, client_time_ms: c }.encode()),
    ];
    let field = prop_oneof![
        Just("null".to_string()),
        Just("1e999".to_string()),
        Just("-1".to_string()),
        Just("4294967296".to_string()),
        Just("\"x\"".to_string()),
        Just("[]".to_string()),
        Just("{}".to_string()),
        any::<i64>().prop_map(|v| v.to_string()),
        any::<f64>().prop_map(|v| format!("{v:e}")),
    ];
    prop_oneof![
        valid.clone(),
        (valid.clone(), any::<usize>()).prop_map(|(m, cut)| {
            let cut = cut % (m.len() + 1);
            m.char_indices().map(|(i, _)| i).take_while(|i| *i <= cut).last().map_or(String::new(), |i| m[..i].to_string())
        }),
        (prop_oneof![Just("input"), Just("hello"), Just("pong"), Just("teleport"), Just("")], field.clone(), field.clone(), field)
            .prop_map(|(t, a, b, c)| format!(r#"{{"type":"{t}","seq":{a},"keys":{b},"yaw":{c},"token":{a},"version":{b},"server_time_ms":{c},"client_time_ms":{a}}}"#)),
        "\\PC{0,64}",
        proptest::collection::vec(any::<u8>(), 0..128).prop_map(|b| String::from_utf8_lossy(&b).into_owned()),
    ]
}

fn world() -> World {
    let herders = vec![
        HerderSetup { pos: glam::DVec2::new(-20.0, 10.0), heading: 0.0, controller: Controller::Human },
        HerderSetup { pos: glam::DVec2::new(20.0, -10.0), heading: 1.0, controller: Controller::Human },
    ];
    let targets = vec![glam::DVec2::new(10.0, 10.0), glam::DVec2::new(-15.0, -5.0), glam::DVec2::new(30.0, 20.0)];
    World::new(TrialSetup { herders, targets, time_limit_s: 60.0, seed: 1 }, WorldParams::default())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: cases(100_000), failure_persistence: None, ..ProptestConfig::default() })]

    /// The decoder: any frame a client may send decodes or is refused, never panics.
    #[test]
    fn the_decoder_never_panics(text in message_like()) {
        if text.len() <= MAX_CLIENT_FRAME_BYTES {
            match ClientMsg::decode(&text) {
                Ok(m) => { let _ = m.encode(); }
                Err(e) => { let _ = (e.code(), e.to_string()); }
            }
        }
        DECODED.fetch_add(1, Ordering::Relaxed);
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: cases(100_000) / 10, failure_persistence: None, ..ProptestConfig::default() })]

    /// The input path: sequences of decoded inputs (any herder, seq, keys, yaw) queued and
    /// applied one per tick as a room does, and stepped: no panic, the world stays finite,
    /// the acks only grow and name an input that was queued.
    #[test]
    fn the_room_input_path_never_panics(frames in proptest::collection::vec(
        (0u32..4, any::<u32>(), any::<u8>(), prop_oneof![any::<f64>(), Just(f64::NAN), Just(f64::INFINITY), Just(1e300), -10.0f64..10.0]), 1..20)) {
        let mut w = world();
        let mut inputs = vec![SeatInputs::new(HumanInput::default()); 2];
        let mut queued: Vec<Vec<u32>> = vec![Vec::new(); 2];
        let mut applied_ack = [0u32; 2];
        for (herder, seq, keys, yaw) in frames {
            // Through the wire format first: what the server reads is what it decodes.
            let text = ClientMsg::Input { seq, keys, yaw }.encode();
            if let Ok(ClientMsg::Input { seq, keys, yaw }) = ClientMsg::decode(&text) {
                let before: Vec<u32> = inputs.iter().map(|s| s.next_seq()).collect();
                if queue_input(&mut inputs, herder, seq, keys, yaw, std::time::Instant::now()) {
                    prop_assert!(yaw.is_finite() && (herder as usize) < 2 && seq >= before[herder as usize]);
                    queued[herder as usize].push(seq);
                }
            }
            for (h, seat) in inputs.iter_mut().enumerate() {
                let ack = seat.ack();
                let (i, _) = seat.next_tick(std::time::Instant::now());
                prop_assert!(i.keys <= 0x0f && i.yaw.is_finite());
                // The ack names an input queued, or one a repeat stood in for (a few past
                // the last applied).
                let applied = queued[h].contains(&seat.ack());
                let stood_in = seat.ack() > applied_ack[h] && seat.ack() - applied_ack[h] <= PRESUMED_TICKS_MAX;
                prop_assert!(seat.ack() >= ack && (seat.ack() == 0 || applied || stood_in));
                if applied {
                    applied_ack[h] = seat.ack();
                }
                for &(used, late) in seat.amends() {
                    prop_assert!(late.keys <= 0x0f && late.yaw.is_finite());
                    w.amend_human_step(h, used, late);
                }
                w.set_input(h, i);
            }
            w.step();
            for h in w.herders() {
                prop_assert!(h.pos.x.is_finite() && h.pos.y.is_finite() && h.heading.is_finite());
            }
            for t in w.targets() {
                prop_assert!(t.pos.x.is_finite() && t.pos.y.is_finite());
            }
            APPLIED.fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// Reports what ran (the counts are only complete once the properties above finished,
/// so this is a summary when run with `--test-threads 1`).
#[test]
fn zz_report() {
    eprintln!(
        "fuzz: {} frames decoded, {} inputs applied and stepped (by the properties finished so far)",
        DECODED.load(Ordering::Relaxed),
        APPLIED.load(Ordering::Relaxed)
    );
}
