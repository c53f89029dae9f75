//! A room: one task owning a `World`, stepping it at exactly 50 Hz locked to wall time,
//! applying each seat's queued inputs one per tick (`inputs.rs`), fanning one serialised snapshot out to every
//! client, logging every tick through the store, and running the trial lifecycle
//! (lobby, countdown, run, inter-trial break; pause and resume on disconnects).

use crate::core::metrics::Metrics;
use crate::core::phase::{Ending, PhaseMachine, Presence, Schedule, Step, Timings};
use crate::core::rooms::{RoomSpec, SeatKind};
use crate::db::store::{HerderRow, Store, StoreCmd, TargetRow, TickRecord, TrialRow, now_iso};
use crate::runtime::clock::Clock;
use crate::runtime::health::RoomHealth;
use crate::runtime::inputs::SeatInputs;
use bytes::Bytes;
use corral_protocol::{self as proto, AttentionReport, HerderSlot, Phase, ServerMsg, TrialOutcome};
use corral_sim::world::HerderKind;
use corral_sim::{Controller, Event, HerderSetup, HumanInput, Outcome, TrialSetup, World, WorldParams};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use std::time::Instant;
use tokio::sync::{broadcast, mpsc, oneshot, watch};

/// Fixed step: [`corral_sim::TICK_US`] (50 Hz).
pub const TICK: Duration = Duration::from_micros(corral_sim::TICK_US);

/// Messages to a room task.
pub enum RoomCmd {
    /// A client authenticated for `herder` (None = spectator) on connection `conn`; a
    /// seat's newer connection replaces the one before (its inputs and leave are ignored).
    Join { herder: Option<u32>, conn: u64, reply: oneshot::Sender<JoinReply> },
    /// Connection `conn` ended.
    Leave { herder: Option<u32>, conn: u64 },
    /// A participant's input, from connection `conn`, read from its socket `at`.
    Input { herder: u32, conn: u64, seq: u32, keys: u8, yaw: f64, at: Instant },
    /// An admin ends the room (the trial running is interrupted; participants' flows go on
    /// to their `interrupted` ending); `reason` is logged with the `admin_ended` event.
    End { reason: String },
    /// An admin's message to everyone in the room (shown as a notice, logged).
    Message { text: String },
    /// A participant's page was hidden or shown again.
    Visibility { herder: u32, conn: u64, hidden: bool },
    /// A participant's attention report for the trial that just ended (already checked by
    /// [`crate::core::attention::check`]); the reply says whether it was stored.
    Attention {
        herder: u32,
        conn: u64,
        trial_index: u32,
        report: Box<AttentionReport>,
        reply: oneshot::Sender<Result<(), String>>,
    },
}

/// What a joining client gets.
pub struct JoinReply {
    /// `Welcome`, already encoded.
    pub welcome: String,
    /// The current trial's `TrialStart` and the latest `PhaseChanged`, to catch up.
    pub catch_up: Vec<Bytes>,
}

/// What the rest of the server holds of a room.
#[derive(Clone)]
pub struct RoomHandle {
    /// Room id.
    pub id: i64,
    /// The spec it runs.
    pub spec: Arc<RoomSpec>,
    /// Commands in.
    pub cmds: mpsc::Sender<RoomCmd>,
    /// Room-wide messages out, encoded once (the same bytes to every client): JSON text,
    /// which starts with `{`, or a binary snapshot frame ([`proto::snapshot`]).
    pub out: broadcast::Sender<Bytes>,
    /// Tick health, seats, current phase.
    pub health: Arc<Mutex<RoomHealth>>,
    /// Turns true when the room has finished (connections to it are then closed).
    pub done: watch::Receiver<bool>,
}

/// Shared pieces a room needs.
#[derive(Clone)]
pub struct RoomEnv {
    /// The store writer.
    pub store: Store,
    /// Process metrics.
    pub metrics: Arc<Metrics>,
    /// Trial ids (from the file's shared allocator).
    pub trial_ids: Arc<crate::db::store::IdAllocator>,
    /// Flips to true on server shutdown.
    pub shutdown: watch::Receiver<bool>,
    /// The 50 Hz beat.
    pub clock: Clock,
    /// The runtime rooms tick on: apart from the one serving sockets and the store, so
    /// a burst of I/O never queues in front of a tick.
    pub runtime: tokio::runtime::Handle,
}

/// Starts the room task.
pub fn spawn(id: i64, spec: RoomSpec, env: RoomEnv) -> (RoomHandle, tokio::task::JoinHandle<()>) {
    let (cmd_tx, cmd_rx) = mpsc::channel(4096);
    let (out, _) = broadcast::channel(128);
    let n = spec.seats.len();
    let seats = spec.seats.clone();
    let replaced = spec.seats.iter().map(|s| spec.partner_replaced && *s != SeatKind::Human).collect();
    let health = Arc::new(Mutex::new(RoomHealth::new(id, &spec)));
    let spec = Arc::new(spec);
    let (done_tx, done) = watch::channel(false);
    let handle = RoomHandle { id, spec: spec.clone(), cmds: cmd_tx, out: out.clone(), health: health.clone(), done };
    let runtime = env.runtime.clone();
    let machine = PhaseMachine::new(
        Schedule { n_trials: spec.trials.len(), repeat: spec.repeat, break_every: spec.break_every },
        Timings {
            countdown: ticks(spec.countdown_s),
            inter_trial: ticks(spec.inter_trial_s),
            long_break: ticks(spec.break_s),
            grace: ticks(spec.grace_s),
            lobby_timeout: ticks(spec.lobby_timeout_s),
            unwatched_end: spec.unwatched_end_s.map(ticks),
        },
    );
    let room = Room {
        id,
        spec,
        env,
        health,
        out,
        cmds: cmd_rx,
        machine,
        trial: None,
        inputs: vec![SeatInputs::new(HumanInput::default()); n],
        conns: vec![None; n],
        connected: vec![false; n],
        catch_up_trial: None,
        catch_up_phase: None,
        seats,
        replaced,
        hidden: vec![false; n],
        last_ended: None,
        watchers: 0,
        beat: Instant::now(),
        done: done_tx,
    };
    let task = runtime.spawn(room.run());
    (handle, task)
}

struct ActiveTrial {
    id: i64,
    world: World,
    /// Whether the trial row has been written (from the countdown on).
    logged: bool,
}

struct Room {
    id: i64,
    spec: Arc<RoomSpec>,
    env: RoomEnv,
    health: Arc<Mutex<RoomHealth>>,
    out: broadcast::Sender<Bytes>,
    cmds: mpsc::Receiver<RoomCmd>,
    /// Lobby, countdown, trial, pause, break, finished: when each begins and ends.
    machine: PhaseMachine,
    trial: Option<ActiveTrial>,
    /// Per seat: the input queue, what was applied, starvation and skip counts.
    inputs: Vec<SeatInputs>,
    /// Per seat: the connection that holds it (inputs from any other are dropped).
    conns: Vec<Option<u64>>,
    connected: Vec<bool>,
    catch_up_trial: Option<Bytes>,
    catch_up_phase: Option<Bytes>,
    /// Per herder slot, as it is filled now: the spec's seats, except those an AA took
    /// over when their participant was lost for good (`on_partner_lost`).
    seats: Vec<SeatKind>,
    /// Per herder slot: taken over by that AA (its trials say `partner_replaced`).
    replaced: Vec<bool>,
    /// Per herder slot: the participant's page says it is hidden.
    hidden: Vec<bool>,
    /// The trial that ended last (index, id) and which seats have reported their
    /// attention for it.
    last_ended: Option<(u32, i64, Vec<bool>)>,
    /// Spectators connected.
    watchers: usize,
    /// When the beat of the tick being run was due (inputs' leads are measured from it).
    beat: Instant,
    done: watch::Sender<bool>,
}

fn ticks(seconds: f64) -> u64 {
    (seconds / TICK.as_secs_f64()).round().max(0.0) as u64
}

impl Room {
    async fn run(mut self) {
        self.env.metrics.rooms.inc();
        self.prepare_trial();
        self.event(None, "room_opened", serde_json::json!({ "kind": self.spec.kind }));
        // Sim time is locked to wall time: the room steps once per beat of the shared
        // clock (beat k is due at start + k * 20 ms), catching up after a stall.
        let clock = self.env.clock.clone();
        let mut beats = clock.beats.clone();
        let mut k = *beats.borrow_and_update();
        let mut shutdown = self.env.shutdown.clone();
        'run: loop {
            tokio::select! {
                r = beats.changed() => if r.is_err() { self.stop(Ending::ServerShutdown); break },
                _ = shutdown.changed() => {
                    self.stop(Ending::ServerShutdown);
                    break;
                }
            }
            let beat = *beats.borrow_and_update();
            // A stall longer than a second is not caught up tick by tick: the gap is
            // logged and the room rejoins the beat (sim time stays consistent).
            if beat.saturating_sub(k) > 50 {
                let skipped = beat - k - 1;
                self.event(None, "stall", serde_json::json!({ "ticks_skipped": skipped }));
                k = beat - 1;
            }
            while k < beat {
                k += 1;
                let late = Instant::now().saturating_duration_since(clock.deadline(k));
                self.env.metrics.tick_lateness.observe(late.as_secs_f64());
                self.health.lock().unwrap().record_lateness(late);
                self.beat = clock.deadline(k);
                self.tick();
                self.env.metrics.ticks.inc();
                if self.machine.phase() == Phase::Finished {
                    break 'run;
                }
            }
        }
        self.env.metrics.rooms.dec();
        self.health.lock().unwrap().finished = true;
        let _ = self.done.send(true);
    }

    fn drain_commands(&mut self) {
        while let Ok(cmd) = self.cmds.try_recv() {
            match cmd {
                RoomCmd::Input { herder, conn, seq, keys, yaw, at } => {
                    if self.conns.get(herder as usize).is_some_and(|c| *c == Some(conn)) {
                        queue_input(&mut self.inputs, herder, seq, keys, yaw, at);
                    }
                }
                RoomCmd::Join { herder, conn, reply } => self.join(herder, conn, reply),
                RoomCmd::Leave { herder, conn } => self.leave(herder, conn),
                RoomCmd::Visibility { herder, conn, hidden } => self.visibility(herder, conn, hidden),
                RoomCmd::End { reason } => {
                    if self.machine.phase() != Phase::Finished {
                        self.event(None, "admin_ended", serde_json::json!({ "reason": reason }));
                        self.stop(Ending::AdminEnded);
                    }
                }
                RoomCmd::Message { text } => {
                    self.event(None, "admin_message", serde_json::json!({ "text": text }));
                    let _ = self.out.send(Bytes::from(ServerMsg::Notice { text }.encode()));
                }
                RoomCmd::Attention { herder, conn, trial_index, report, reply } => {
                    let _ = reply.send(self.attention(herder, conn, trial_index, *report));
                }
            }
        }
    }

    fn join(&mut self, herder: Option<u32>, conn: u64, reply: oneshot::Sender<JoinReply>) {
        // A participant whose seat an AA took over may still open the room: they watch.
        let herder = herder.filter(|h| !self.replaced[*h as usize]);
        let resumed = match herder {
            Some(h) => {
                let h = h as usize;
                let before = self.health.lock().unwrap().seats[h].joins > 0;
                if self.connected[h] {
                    // A newer connection took the seat from a stale one: what the old one
                    // queued is dropped, the room goes on.
                    self.inputs[h].release();
                    self.event(None, "seat_replaced", serde_json::json!({ "herder": h }));
                } else {
                    self.event(
                        None,
                        if before { "seat_reconnected" } else { "seat_connected" },
                        serde_json::json!({ "herder": h }),
                    );
                }
                self.connected[h] = true;
                self.conns[h] = Some(conn);
                // A new page starts visible (it says so when it is not).
                self.hidden[h] = false;
                self.health.lock().unwrap().seat_joined(h);
                before
            }
            None => {
                self.watchers += 1;
                false
            }
        };
        let welcome = ServerMsg::Welcome {
            version: proto::PROTOCOL_VERSION.into(),
            room_id: self.id,
            herder,
            n_trials: self.spec.trials.len() as u32,
            field: field_info(),
            resumed,
            next_seq: herder.map_or(1, |h| self.inputs[h as usize].next_seq()),
        }
        .encode();
        let catch_up = self.catch_up_trial.iter().chain(self.catch_up_phase.iter()).cloned().collect();
        let _ = reply.send(JoinReply { welcome, catch_up });
        // A countdown, trial or break goes on with what was left of it.
        if self.all_humans_present() && self.machine.all_back() {
            self.event(None, "resumed", serde_json::json!({}));
            self.phase_changed(Some("resumed"));
        }
    }

    fn leave(&mut self, herder: Option<u32>, conn: u64) {
        let Some(h) = herder.map(|h| h as usize) else {
            self.watchers = self.watchers.saturating_sub(1);
            return;
        };
        if self.replaced[h] {
            self.watchers = self.watchers.saturating_sub(1);
            return;
        }
        if self.conns[h] != Some(conn) {
            return; // a connection that was replaced by a newer one
        }
        self.conns[h] = None;
        self.connected[h] = false;
        let was_hidden = std::mem::take(&mut self.hidden[h]);
        self.inputs[h].release();
        self.health.lock().unwrap().seat_left(h);
        self.event(None, "seat_disconnected", serde_json::json!({ "herder": h }));
        // A seat already paused for its hidden tab stays paused (the reason changes).
        if self.machine.seat_left() || (was_hidden && self.spec.pause_when_hidden && self.machine.phase() == Phase::Paused) {
            self.event(None, "paused", serde_json::json!({ "herder": h, "grace_s": self.spec.grace_s }));
            self.phase_changed(Some("seat_disconnected"));
        }
    }

    /// A participant's page was hidden or shown: logged; with `pause_when_hidden` a hidden
    /// seat counts as empty (the room pauses, the grace window runs) until it is shown.
    fn visibility(&mut self, herder: u32, conn: u64, hidden: bool) {
        let h = herder as usize;
        if self.conns.get(h) != Some(&Some(conn)) || self.replaced[h] || self.hidden[h] == hidden {
            return;
        }
        self.hidden[h] = hidden;
        self.event(None, if hidden { "tab_hidden" } else { "tab_visible" }, serde_json::json!({ "herder": h }));
        if !self.spec.pause_when_hidden {
            return;
        }
        if hidden {
            if self.machine.seat_left() {
                self.event(
                    None,
                    "paused",
                    serde_json::json!({ "herder": h, "grace_s": self.spec.grace_s, "reason": "tab_hidden" }),
                );
                self.phase_changed(Some("tab_hidden"));
            }
        } else if self.all_humans_present() && self.machine.all_back() {
            self.event(None, "resumed", serde_json::json!({}));
            self.phase_changed(Some("resumed"));
        }
    }

    /// Stores a seat's attention report for the trial that ended last: once per seat and
    /// trial, from the connection holding a human seat. The error says why not.
    fn attention(&mut self, herder: u32, conn: u64, trial_index: u32, report: AttentionReport) -> Result<(), String> {
        let h = herder as usize;
        if self.conns.get(h) != Some(&Some(conn)) || self.replaced[h] {
            return Err("this connection does not hold a participant's seat".into());
        }
        let Some((index, trial_id, reported)) = self.last_ended.as_mut() else {
            return Err("no trial has ended in this room yet".into());
        };
        if *index != trial_index {
            return Err(format!("trial {trial_index} is not the trial that ended last ({index})"));
        }
        if reported[h] {
            return Err(format!("the attention of trial {trial_index} was already reported"));
        }
        reported[h] = true;
        let flags = self.spec.attention.flags(&report);
        let cmd =
            StoreCmd::Attention { trial_id: *trial_id, herder, report: Box::new(report), flags: flags.join(","), at: now_iso() };
        self.log(cmd);
        Ok(())
    }

    /// Every human seat connected (and, with `pause_when_hidden`, its page visible).
    fn all_humans_present(&self) -> bool {
        (0..self.seats.len())
            .all(|h| self.seats[h] != SeatKind::Human || (self.connected[h] && !(self.spec.pause_when_hidden && self.hidden[h])))
    }

    fn tick(&mut self) {
        self.drain_commands();
        let presence =
            Presence { all_humans: self.all_humans_present(), anyone: self.watchers > 0 || self.connected.iter().any(|c| *c) };
        let in_progress = self.machine.trial_in_progress();
        match self.machine.tick(presence) {
            Step::Wait => {}
            Step::LobbyFilled => self.begin_countdown(),
            Step::Started => {
                self.log_tick();
                self.phase_changed(None);
            }
            Step::Run => self.step(),
            Step::NextTrial => {
                self.prepare_trial();
                self.begin_countdown();
            }
            Step::End(Ending::GraceExpired) if self.replace_lost_seats(in_progress) => {}
            Step::End(why) => return self.ended(why, in_progress),
            Step::Done => return,
        }
        self.broadcast_snapshot();
    }

    fn condition(&self) -> &corral_sim::TrialCondition {
        let id = self.spec.trials[self.machine.run_pos() % self.spec.trials.len()];
        self.spec.conditions.trial(id).expect("trial ids are validated when the room is made")
    }

    /// Builds the world of the trial at `run_pos` (not yet logged).
    fn prepare_trial(&mut self) {
        let cond = self.condition().clone();
        let seed = self.spec.seed.wrapping_add(self.machine.run_pos() as u64);
        let sel = self.spec.model.selection.clone();
        let stats: Vec<_> = {
            let health = self.health.lock().unwrap();
            (0..self.seats.len()).map(|i| health.decision_stats(i)).collect()
        };
        let herders = cond
            .herders
            .iter()
            .zip(&self.seats)
            .enumerate()
            .map(|(i, (h, seat))| HerderSetup {
                pos: h.pos,
                heading: h.heading,
                controller: match seat {
                    SeatKind::Human => Controller::Human,
                    SeatKind::Artificial { policy } => Controller::Artificial {
                        dpmp: self.spec.model.dpmp_for(cond.dpmp.as_ref()),
                        selection: sel.clone(),
                        // Timed into the seat's health (`core::decisions`).
                        selector: match &stats[i] {
                            Some(stats) => policy.timed_selector_for(&self.spec.model, stats),
                            None => policy.selector_for(&self.spec.model),
                        },
                    },
                },
            })
            .collect();
        let time_limit_s = self.spec.time_limit_s.unwrap_or(cond.trial_length_s);
        let world =
            World::new(TrialSetup { herders, targets: cond.targets.clone(), time_limit_s, seed }, self.spec.model.world.clone());
        for (i, h) in cond.herders.iter().enumerate() {
            self.inputs[i].reset_trial(HumanInput { keys: 0, yaw: h.heading });
        }
        let Some(id) = self.env.trial_ids.take() else {
            // The database refused two id blocks in a row: nothing can be logged.
            tracing::error!("room {}: no trial id available (the database refuses writes); ending the room", self.id);
            self.trial = None;
            self.stop(Ending::StoreUnavailable);
            return;
        };
        self.trial = Some(ActiveTrial { id, world, logged: false });
    }

    fn begin_countdown(&mut self) {
        let cond = self.condition().clone();
        let trial_index = self.machine.run_pos() as u32;
        let seed = self.spec.seed.wrapping_add(self.machine.run_pos() as u64);
        let time_limit_s = self.spec.time_limit_s.unwrap_or(cond.trial_length_s);
        let Some(trial) = self.trial.as_mut() else { return };
        let agents: Vec<serde_json::Value> = self
            .seats
            .iter()
            .enumerate()
            .map(|(i, s)| match s {
                SeatKind::Human => serde_json::json!({ "herder": i, "kind": "human" }),
                SeatKind::Artificial { policy } => {
                    let mut a = serde_json::json!({
                        "herder": i, "kind": "artificial",
                        "dpmp": self.spec.model.dpmp_for(cond.dpmp.as_ref()), "selection": self.spec.model.selection,
                    });
                    if let (Some(a), serde_json::Value::Object(p)) = (a.as_object_mut(), policy.provenance()) {
                        a.extend(p);
                    }
                    if self.replaced[i] {
                        a["partner_replaced"] = serde_json::Value::Bool(true);
                    }
                    a
                }
            })
            .collect();
        trial.logged = true;
        let id = trial.id;
        self.log(StoreCmd::Trial(Box::new(TrialRow {
            id,
            room_id: self.id,
            trial_index,
            condition_source: self.spec.conditions_source.clone(),
            condition_trial_id: cond.trial_id,
            seed,
            time_limit_s,
            agents: serde_json::Value::Array(agents),
            // The world's parameters, the profile they came from and every override.
            params: serde_json::json!({
                "profile": self.spec.model.profile,
                "world": self.spec.model.world,
                "overrides": self.spec.model.overrides,
                // What the participants' screens showed beyond the thesis' view.
                "display": { "cow_markers": self.spec.cow_markers, "readable_cows": self.spec.readable_cows },
            }),
            started_at: now_iso(),
        })));
        self.event(
            Some(id),
            "trial_started",
            serde_json::json!({ "trial_index": trial_index, "condition_trial_id": cond.trial_id }),
        );
        let msg = ServerMsg::TrialStart {
            trial_index,
            n_trials: self.spec.trials.len() as u32,
            condition_trial_id: cond.trial_id,
            herders: self
                .seats
                .iter()
                .map(|s| match s {
                    SeatKind::Human => HerderSlot { kind: proto::HerderKind::Human, policy: None },
                    // In a study the AA condition is the participant's between-subjects
                    // condition: it is withheld from everyone on the socket (admins see it
                    // in the admin API).
                    SeatKind::Artificial { policy } => HerderSlot {
                        kind: proto::HerderKind::Artificial,
                        policy: self.spec.study_id.is_none().then(|| policy.name()),
                    },
                })
                .collect(),
            n_targets: cond.targets.len() as u32,
            time_limit_s,
            countdown_s: self.spec.countdown_s,
            cow_markers: self.spec.cow_markers,
            readable_cows: self.spec.readable_cows,
        };
        let bytes = Bytes::from(msg.encode());
        self.catch_up_trial = Some(bytes.clone());
        let _ = self.out.send(bytes);
        self.machine.begin_countdown();
        self.phase_changed(None);
    }

    fn step(&mut self) {
        let Some(trial) = self.trial.as_mut() else { return };
        // Exactly one input per seat per tick: the next queued, or the last again (standing
        // in for a late one).
        let mut health = self.health.lock().unwrap();
        for (h, seat) in self.inputs.iter_mut().enumerate() {
            let (input, skipped) = seat.next_tick(self.beat);
            for &(used, late) in seat.amends() {
                trial.world.amend_human_step(h, used, late);
            }
            trial.world.set_input(h, input);
            if seat.was_starved() {
                self.env.metrics.input_starved.inc();
            }
            if skipped > 0 {
                self.env.metrics.input_skipped.inc_by(skipped);
            }
            let late = seat.late_since();
            if late > 0 {
                self.env.metrics.input_late.inc_by(late);
            }
            health.seat_inputs(h, seat.starved, seat.skipped, seat.depth(), seat.lead_us());
        }
        drop(health);
        let outcome = trial.world.step();
        self.log_tick();
        self.log_world_events();
        if let Some(o) = outcome {
            let outcome = match o {
                Outcome::Contained => TrialOutcome::Contained,
                Outcome::Timeout => TrialOutcome::Timeout,
            };
            self.end_trial(outcome, None);
            let is_break = self.machine.trial_ended();
            self.phase_changed(is_break.then_some("break"));
        }
    }

    fn log_tick(&mut self) {
        if !self.spec.log_trials {
            return;
        }
        let Some(trial) = self.trial.as_ref() else { return };
        let w = &trial.world;
        let herders = w
            .herders()
            .iter()
            .enumerate()
            .map(|(i, h)| {
                let keys = (h.kind == HerderKind::Human).then(|| w.input(i).keys);
                let target = w.current_target(i).map(|t| t as u8);
                HerderRow(h.pos.x, h.pos.y, h.heading, h.vel.x, h.vel.y, keys, target)
            })
            .collect();
        let targets = w.targets().iter().map(|t| TargetRow(t.pos.x, t.pos.y, t.vel.x, t.vel.y, t.contained)).collect();
        self.log(StoreCmd::Tick(TickRecord { trial_id: trial.id, tick: w.tick(), herders, targets, time_s: None }));
    }

    fn log_world_events(&mut self) {
        let Some(trial) = self.trial.as_mut() else { return };
        let events: Vec<_> = trial.world.drain_events().collect();
        let mut failures = trial.world.drain_selector_errors().collect::<Vec<_>>().into_iter();
        // The policies the watchdog overrode (rare: named only when it fires).
        let names: Vec<Option<String>> = if events.iter().any(|e| matches!(e.event, Event::FallbackStarted { .. })) {
            (0..trial.world.herders().len()).map(|h| trial.world.selector_name(h)).collect()
        } else {
            Vec::new()
        };
        let id = trial.id;
        for e in events {
            let (kind, data) = match e.event {
                Event::EngagementStarted { herder, target } => {
                    ("engagement_started", serde_json::json!({ "herder": herder, "target": target }))
                }
                Event::EngagementEnded { herder, target } => {
                    ("engagement_ended", serde_json::json!({ "herder": herder, "target": target }))
                }
                Event::Contained { target } => ("contained", serde_json::json!({ "target": target })),
                Event::Escaped { target } => ("escaped", serde_json::json!({ "target": target })),
                Event::TargetChanged { herder, from, to } => {
                    ("target_changed", serde_json::json!({ "herder": herder, "from": from, "to": to }))
                }
                Event::TrialEnded { outcome } => ("trial_ended", serde_json::json!({ "outcome": outcome })),
                Event::FallbackStarted { herder } => {
                    let policy = names.get(herder).cloned().flatten();
                    tracing::info!(room = self.id, herder, "no progress: the AA's selector gives way to SCA");
                    ("fallback_started", serde_json::json!({ "herder": herder, "policy": policy, "to": "sca" }))
                }
                Event::FallbackEnded { herder } => ("fallback_ended", serde_json::json!({ "herder": herder })),
                Event::SelectorFailed { herder } => {
                    // Failures come in the same order as their events.
                    let message = failures.next().map(|(_, _, m)| m).unwrap_or_default();
                    tracing::warn!(room = self.id, herder, %message, "target selector failed; it keeps its last decision");
                    ("selector_failed", serde_json::json!({ "herder": herder, "message": message }))
                }
            };
            self.log(StoreCmd::Event {
                room_id: self.id,
                trial_id: Some(id),
                tick: Some(e.tick),
                kind: kind.into(),
                data,
                at: now_iso(),
            });
        }
    }

    fn end_trial(&mut self, outcome: TrialOutcome, reason: Option<&str>) {
        let Some(trial) = self.trial.as_mut() else { return };
        if !trial.logged {
            return;
        }
        trial.logged = false;
        let (id, ticks, duration_s) = (trial.id, trial.world.tick(), trial.world.time());
        let outcome_s = match outcome {
            TrialOutcome::Contained => "contained",
            TrialOutcome::Timeout => "timeout",
            TrialOutcome::Interrupted => "interrupted",
        };
        self.log(StoreCmd::TrialEnded {
            id,
            outcome: outcome_s.into(),
            reason: reason.map(str::to_string),
            duration_s,
            ticks,
            at: now_iso(),
        });
        if outcome == TrialOutcome::Interrupted {
            self.event(Some(id), "trial_interrupted", serde_json::json!({ "reason": reason, "ticks": ticks }));
        }
        self.health.lock().unwrap().trial_ended(id, outcome_s, ticks);
        self.last_ended = Some((self.machine.run_pos() as u32, id, vec![false; self.seats.len()]));
        let msg = ServerMsg::TrialEnd { trial_index: self.machine.run_pos() as u32, outcome, duration_s };
        let _ = self.out.send(Bytes::from(msg.encode()));
    }

    /// The room ended (the machine is finished): the trial in progress is recorded as
    /// interrupted, then the room's end.
    fn ended(&mut self, why: Ending, in_progress: bool) {
        let reason = why.reason();
        if why.interrupts(in_progress) {
            self.end_trial(TrialOutcome::Interrupted, Some(reason));
        }
        self.health.lock().unwrap().end_reason = Some(reason.to_string());
        self.phase_changed(Some(reason));
        self.log(StoreCmd::RoomEnded { id: self.id, reason: reason.into(), at: now_iso() });
        self.event(None, "room_finished", serde_json::json!({ "reason": reason }));
    }

    /// The grace window ran out: with an `on_partner_lost` AA and a participant still
    /// here, that AA takes every empty human seat over and the room goes on to its next
    /// trial (the paused one is interrupted, `partner_lost`); true when it did.
    fn replace_lost_seats(&mut self, in_progress: bool) -> bool {
        let Some(policy) = self.spec.on_partner_lost.clone() else { return false };
        let lost: Vec<usize> =
            (0..self.seats.len()).filter(|&h| self.seats[h] == SeatKind::Human && !self.connected[h]).collect();
        let stays = (0..self.seats.len()).any(|h| self.seats[h] == SeatKind::Human && self.connected[h]);
        if lost.is_empty() || !stays {
            return false;
        }
        if in_progress {
            self.end_trial(TrialOutcome::Interrupted, Some("partner_lost"));
        }
        for &h in &lost {
            self.seats[h] = SeatKind::Artificial { policy: policy.clone() };
            self.replaced[h] = true;
            self.inputs[h].release();
            self.health.lock().unwrap().seat_replaced_by_aa(h);
            self.event(None, "partner_replaced", serde_json::json!({ "herder": h, "policy": policy.name() }));
        }
        self.machine.go_on_after_grace();
        self.phase_changed(Some("partner_replaced"));
        true
    }

    /// Server shutdown: the running trial is interrupted and the room closed.
    fn stop(&mut self, why: Ending) {
        let in_progress = self.machine.trial_in_progress();
        self.machine.end(why);
        self.ended(why, in_progress);
    }

    fn phase_changed(&mut self, reason: Option<&str>) {
        let waiting_for = self
            .seats
            .iter()
            .enumerate()
            .filter(|(i, s)| **s == SeatKind::Human && !(self.connected[*i] && !(self.spec.pause_when_hidden && self.hidden[*i])))
            .map(|(i, _)| i as u32)
            .collect();
        let seconds_left = self.machine.ticks_left().map(|t| t as f64 * TICK.as_secs_f64());
        let msg = ServerMsg::PhaseChanged {
            phase: self.machine.phase(),
            reason: reason.map(str::to_string),
            waiting_for,
            seconds_left,
        };
        let bytes = Bytes::from(msg.encode());
        self.catch_up_phase = Some(bytes.clone());
        let _ = self.out.send(bytes);
        let mut h = self.health.lock().unwrap();
        h.phase = self.machine.phase();
        h.trial_index = self.machine.run_pos() as u32;
    }

    fn broadcast_snapshot(&mut self) {
        let Some(trial) = self.trial.as_ref() else { return };
        let w = &trial.world;
        let phase_left_s = self.machine.ticks_left().map(|t| t as f64 * TICK.as_secs_f64());
        let msg = ServerMsg::Snapshot {
            tick: w.tick(),
            phase: self.machine.phase(),
            trial_index: self.machine.run_pos() as u32,
            acks: self.inputs.iter().map(SeatInputs::ack).collect(),
            queued: self.inputs.iter().map(|s| s.depth() as u32).collect(),
            leads_us: self.inputs.iter().map(SeatInputs::lead_us).collect(),
            herders: w
                .herders()
                .iter()
                .map(|h| proto::HerderState { x: h.pos.x, y: h.pos.y, heading: h.heading, vx: h.vel.x, vy: h.vel.y })
                .collect(),
            targets: w
                .targets()
                .iter()
                .map(|t| proto::TargetState { x: t.pos.x, y: t.pos.y, vx: t.vel.x, vy: t.vel.y, contained: t.contained })
                .collect(),
            phase_left_s,
        };
        // One serialisation, binary (a third of a tick's work as JSON); every receiver
        // shares the same bytes.
        let _ = self.out.send(Bytes::from(msg.encode_binary().expect("a snapshot has a binary frame")));
    }

    /// Sends `cmd` to the store writer, unless the room does not log its trials
    /// ([`RoomSpec::log_trials`] off: the demo room): then only its room-level rows go
    /// (its end, events outside a trial), never a trial, a tick or a trial's event.
    fn log(&self, cmd: StoreCmd) {
        let of_a_trial = matches!(
            cmd,
            StoreCmd::Trial(_)
                | StoreCmd::Tick(_)
                | StoreCmd::TrialEnded { .. }
                | StoreCmd::Event { trial_id: Some(_), .. }
                | StoreCmd::Attention { .. }
        );
        if self.spec.log_trials || !of_a_trial {
            self.env.store.send(cmd);
        }
    }

    fn event(&self, trial_id: Option<i64>, kind: &str, data: serde_json::Value) {
        let tick = self.trial.as_ref().filter(|t| t.logged).map(|t| t.world.tick());
        let trial_id = trial_id.or_else(|| self.trial.as_ref().filter(|t| t.logged).map(|t| t.id));
        self.log(StoreCmd::Event { room_id: self.id, trial_id, tick, kind: kind.into(), data, at: now_iso() });
    }
}

/// The room's input path: a client's input for `herder` (read `at`), queued for the
/// coming ticks if it is for a seat of the room, newer than every one before and finite
/// (only the four movement bits are kept). Returns whether it was queued. Anything else
/// is dropped.
pub fn queue_input(inputs: &mut [SeatInputs], herder: u32, seq: u32, keys: u8, yaw: f64, at: Instant) -> bool {
    inputs.get_mut(herder as usize).is_some_and(|s| s.push(seq, keys, yaw, at))
}

/// The field as clients need it.
pub fn field_info() -> proto::FieldInfo {
    let w = WorldParams::default();
    proto::FieldInfo {
        half_width: w.half_width,
        half_depth: w.half_depth,
        cz_radius: w.cz_radius,
        dt: w.dt,
        human_speed: w.human_speed,
        herder_radius: w.herder_radius,
    }
}
