//! Decision times inside a running server: rooms whose artificial herders run the shipped
//! models, `plan` and SCA report in their health, per artificial seat, how many calls
//! did the policy's work and how long they took, and `plan`'s plans timed off the tick.

use crate::common;

use common::{TestServer, admin_login, admin_post};
use corral_protocol::http::{DecisionHealth, RoomDetail};
use serde_json::json;
use std::time::Duration;

/// Within a tick (20 ms): what "sane" means for a decision taken inside one.
const TICK_US: f64 = 20_000.0;

fn sane(d: &DecisionHealth, what: &str) {
    assert!(d.decisions >= 1 && d.decisions <= d.calls, "{what}: {d:?}");
    assert!(d.p50_us > 0.0 && d.p50_us <= d.p99_us && d.p99_us <= d.max_us, "{what}: {d:?}");
    assert!(d.p99_us < TICK_US, "{what}: p99 {} µs", d.p99_us);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn rooms_time_each_artificial_herders_decisions() {
    let mut s = TestServer::start().await;
    let a = admin_login(&s).await;
    let mut ids = Vec::new();
    // `plan` is an admin's (its rollouts cost CPU): both rooms are opened by one.
    for policy in ["onnx:hs-drl,onnx:sp-drl", "plan,sca"] {
        let req = json!({ "kind": "aa-aa", "policy": policy, "repeat": true, "countdown_s": 0, "inter_trial_s": 0 });
        let (code, room) = admin_post(&s, &a, "/api/admin/rooms", req).await;
        assert_eq!(code, 201, "{room}");
        ids.push(room["room_id"].as_i64().unwrap());
    }
    // 8 s of play: 32 decision ticks per AA, four 2 s periods of a v2 model or a plan.
    tokio::time::sleep(Duration::from_secs(8)).await;
    let mut rooms = Vec::new();
    for id in &ids {
        let r = reqwest::get(s.http(&format!("/api/rooms/{id}"))).await.unwrap();
        assert_eq!(r.status(), 200);
        rooms.push(r.json::<RoomDetail>().await.unwrap().health);
    }
    for r in &rooms {
        assert!(r.lateness.ticks >= 250, "room {} ticked {} times", r.room_id, r.lateness.ticks);
        assert!(r.seats.iter().all(|s| s.decisions.as_ref().is_some_and(|d| d.calls >= 10)), "{:?}", r.seats);
    }
    let seat = |room: usize, h: usize| rooms[room].seats[h].decisions.clone().unwrap();
    let (hs, sp, plan, sca) = (seat(0, 0), seat(0, 1), seat(1, 0), seat(1, 1));
    eprintln!("onnx:hs-drl {hs:?}\nonnx:sp-drl {sp:?}\nplan {plan:?}\nsca {sca:?}");

    // The learned policies: only their inferences are timed, at events (never every call).
    for (d, name) in [(&hs, "onnx:hs-drl"), (&sp, "onnx:sp-drl")] {
        sane(d, name);
        assert!(d.decisions < d.calls, "{name} inferred at every decision tick: {d:?}");
        assert!(d.plan.is_none());
    }
    // A heuristic decides at every call.
    sane(&sca, "sca");
    assert_eq!(sca.decisions, sca.calls);
    assert!(sca.plan.is_none());
    // What is timed is the call itself: an inference costs more than SCA's arithmetic.
    assert!(hs.p50_us > sca.p50_us && sp.p50_us > sca.p50_us, "hs {hs:?} sp {sp:?} sca {sca:?}");

    // `plan`: every call is its on-tick work (a poll or a plan's start), and the plans
    // themselves are timed on their thread, far longer than a poll.
    sane(&plan, "plan");
    assert_eq!(plan.decisions, plan.calls);
    let p = plan.plan.clone().expect("plan's plans are reported");
    assert!(p.plans >= 2, "{p:?}");
    assert!(p.p50_ms > 0.0 && p.p50_ms <= p.p99_ms && p.p99_ms <= p.max_ms, "{p:?}");
    assert!(p.p50_ms * 1e3 > plan.p50_us, "a plan ({} ms) is not a poll ({} µs)", p.p50_ms, plan.p50_us);

    // The same numbers in the anonymous list of rooms.
    let list: Vec<corral_protocol::http::RoomHealthView> =
        reqwest::get(s.http("/api/rooms")).await.unwrap().json().await.unwrap();
    let listed = list.iter().find(|r| r.room_id == ids[1]).unwrap();
    assert!(listed.seats[0].decisions.as_ref().is_some_and(|d| d.plan.is_some() && d.calls >= plan.calls));
    s.shutdown().await;
}
