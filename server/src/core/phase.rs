//! The room phase machine: lobby → countdown → running → inter-trial → … → finished,
//! with pauses when a participant drops out, in ticks and nothing else. The room task
//! (`runtime::room`) feeds it who is connected and does what it answers (prepare and log
//! trials, step the world, broadcast); every rule about *when* lives here, pure, so it is
//! tested without a server.

use corral_protocol::Phase;

/// What a room is scheduled to run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Schedule {
    /// Trials in the run.
    pub n_trials: usize,
    /// Start again from the first after the last (demo and load rooms).
    pub repeat: bool,
    /// A long break after every this many trials (0 = never).
    pub break_every: u32,
}

/// How long each wait lasts, ticks (each at least 1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Timings {
    pub countdown: u64,
    pub inter_trial: u64,
    pub long_break: u64,
    /// A dropped participant is waited for this long.
    pub grace: u64,
    /// A lobby that does not fill ends after this long.
    pub lobby_timeout: u64,
    /// A room nobody is connected to ends after this long (None = never).
    pub unwatched_end: Option<u64>,
}

/// Who is there, as the room sees it at a tick.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Presence {
    /// Every human seat has a connection.
    pub all_humans: bool,
    /// Some seat or spectator is connected.
    pub anyone: bool,
}

/// What the room must do at this tick.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Step {
    /// Nothing but the snapshot (a lobby waiting, a countdown or pause counting down).
    Wait,
    /// The lobby is full: prepare the trial and call [`PhaseMachine::begin_countdown`].
    LobbyFilled,
    /// The countdown is over: the trial runs from this tick (now [`Phase::Running`]).
    Started,
    /// Step the world once; call [`PhaseMachine::trial_ended`] when it finishes.
    Run,
    /// The break is over: prepare trial [`PhaseMachine::run_pos`] and begin its countdown.
    NextTrial,
    /// The room ends now (now [`Phase::Finished`]), the running trial interrupted first
    /// when [`Ending::interrupts`] says so.
    End(Ending),
    /// Already finished.
    Done,
}

/// Why a room ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Ending {
    /// Every trial ran.
    AllTrialsDone,
    /// The lobby did not fill in time.
    LobbyTimeout,
    /// A dropped participant did not come back within the grace window.
    GraceExpired,
    /// Nobody was connected for too long.
    Abandoned,
    /// The server is shutting down.
    ServerShutdown,
    /// The database refused trial ids: nothing more could be logged.
    StoreUnavailable,
    /// An admin ended it (their reason is the `admin_ended` event's).
    AdminEnded,
}

impl Ending {
    /// The reason recorded with the room and sent to clients.
    pub fn reason(self) -> &'static str {
        match self {
            Ending::AllTrialsDone => "all_trials_done",
            Ending::LobbyTimeout => "lobby_timeout",
            Ending::GraceExpired => "grace_expired",
            Ending::Abandoned => "abandoned",
            Ending::ServerShutdown => "server_shutdown",
            Ending::StoreUnavailable => "store_unavailable",
            Ending::AdminEnded => "admin_ended",
        }
    }
}

/// The phase of one room and the counters that move it.
#[derive(Clone, Debug)]
pub struct PhaseMachine {
    schedule: Schedule,
    timings: Timings,
    phase: Phase,
    /// The phase a pause interrupted, and what was left of it.
    paused_from: Phase,
    paused_left: u64,
    /// Ticks left of the countdown, break or grace window.
    left: u64,
    run_pos: usize,
    lobby_ticks: u64,
    unwatched_ticks: u64,
}

impl PhaseMachine {
    /// A room in its lobby, before its first trial.
    pub fn new(schedule: Schedule, timings: Timings) -> Self {
        Self {
            schedule,
            timings,
            phase: Phase::Lobby,
            paused_from: Phase::Lobby,
            paused_left: 0,
            left: 0,
            run_pos: 0,
            lobby_ticks: 0,
            unwatched_ticks: 0,
        }
    }

    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// Position in the run (counts up across repeats); the trial is `run_pos % n_trials`.
    pub fn run_pos(&self) -> usize {
        self.run_pos
    }

    /// Ticks left of a countdown, pause or break (None in other phases).
    pub fn ticks_left(&self) -> Option<u64> {
        matches!(self.phase, Phase::Countdown | Phase::Paused | Phase::InterTrial).then_some(self.left)
    }

    /// Whether ending the room now interrupts a trial (one counting down, running or paused).
    pub fn trial_in_progress(&self) -> bool {
        matches!(self.phase, Phase::Countdown | Phase::Running | Phase::Paused)
    }

    /// One tick.
    pub fn tick(&mut self, presence: Presence) -> Step {
        if self.phase == Phase::Finished {
            return Step::Done;
        }
        // Nobody connected for too long (after the lobby, which has its own timeout).
        if self.phase != Phase::Lobby && !presence.anyone {
            self.unwatched_ticks += 1;
        } else {
            self.unwatched_ticks = 0;
        }
        if let Some(limit) = self.timings.unwatched_end
            && self.unwatched_ticks >= limit.max(1)
        {
            return self.end(Ending::Abandoned);
        }
        match self.phase {
            Phase::Lobby => {
                if presence.all_humans {
                    return Step::LobbyFilled;
                }
                self.lobby_ticks += 1;
                if self.lobby_ticks >= self.timings.lobby_timeout.max(1) {
                    return self.end(Ending::LobbyTimeout);
                }
                Step::Wait
            }
            Phase::Countdown => {
                self.left = self.left.saturating_sub(1);
                if self.left == 0 {
                    self.phase = Phase::Running;
                    return Step::Started;
                }
                Step::Wait
            }
            Phase::Running => Step::Run,
            Phase::Paused => {
                self.left = self.left.saturating_sub(1);
                if self.left == 0 {
                    return self.end(Ending::GraceExpired);
                }
                Step::Wait
            }
            Phase::InterTrial => {
                self.left = self.left.saturating_sub(1);
                if self.left > 0 {
                    return Step::Wait;
                }
                self.run_pos += 1;
                if self.run_pos >= self.schedule.n_trials && !self.schedule.repeat {
                    return self.end(Ending::AllTrialsDone);
                }
                Step::NextTrial
            }
            Phase::Finished => Step::Done,
        }
    }

    /// A trial's countdown begins (after [`Step::LobbyFilled`] or [`Step::NextTrial`]).
    pub fn begin_countdown(&mut self) {
        self.phase = Phase::Countdown;
        self.left = self.timings.countdown.max(1);
    }

    /// The running trial finished: the inter-trial wait begins. True when it is a long
    /// break (every `break_every` trials, unless no trial follows).
    pub fn trial_ended(&mut self) -> bool {
        let done = self.run_pos as u32 + 1;
        let more = self.schedule.repeat || self.run_pos + 1 < self.schedule.n_trials;
        let is_break = self.schedule.break_every > 0 && done.is_multiple_of(self.schedule.break_every) && more;
        self.phase = Phase::InterTrial;
        self.left = if is_break { self.timings.long_break } else { self.timings.inter_trial }.max(1);
        is_break
    }

    /// A human seat lost its connection: a countdown, trial or break pauses (true), for
    /// the grace window; in the lobby or an existing pause nothing changes (false).
    pub fn seat_left(&mut self) -> bool {
        if !matches!(self.phase, Phase::Countdown | Phase::Running | Phase::InterTrial) {
            return false;
        }
        self.paused_from = self.phase;
        self.paused_left = self.left;
        self.phase = Phase::Paused;
        self.left = self.timings.grace;
        true
    }

    /// Every human seat is connected again: a pause resumes what it interrupted, with
    /// what was left of it (true); otherwise nothing changes (false).
    pub fn all_back(&mut self) -> bool {
        if self.phase != Phase::Paused {
            return false;
        }
        self.phase = self.paused_from;
        self.left = self.paused_left;
        true
    }

    /// The grace window ran out ([`Ending::GraceExpired`]) but the room goes on, an AA in
    /// the lost seat (`on_partner_lost`): a paused break goes on with what was left of
    /// it; a paused countdown or trial is over (the room records it interrupted) and the
    /// break before the next trial begins (after the last, the room is done).
    pub fn go_on_after_grace(&mut self) {
        self.phase = Phase::InterTrial;
        self.left = if self.paused_from == Phase::InterTrial { self.paused_left } else { self.timings.inter_trial }.max(1);
    }

    /// Ends the room (shutdown, or an [`Step::End`] the room acts on).
    pub fn end(&mut self, why: Ending) -> Step {
        let step = Step::End(why);
        self.phase = Phase::Finished;
        step
    }
}

impl Ending {
    /// Whether the trial that was in progress when the room ended is recorded as
    /// interrupted (a countdown, a running trial or a pause; not a lobby or a break).
    pub fn interrupts(self, was_in_progress: bool) -> bool {
        was_in_progress && self != Ending::LobbyTimeout && self != Ending::AllTrialsDone
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const T: Timings =
        Timings { countdown: 3, inter_trial: 2, long_break: 5, grace: 4, lobby_timeout: 10, unwatched_end: Some(6) };
    const HERE: Presence = Presence { all_humans: true, anyone: true };
    const ALONE: Presence = Presence { all_humans: false, anyone: true };
    const NOBODY: Presence = Presence { all_humans: false, anyone: false };

    fn machine(n_trials: usize, break_every: u32) -> PhaseMachine {
        PhaseMachine::new(Schedule { n_trials, repeat: false, break_every }, T)
    }

    /// Ticks until the machine answers something other than `Wait`.
    fn until_not_wait(m: &mut PhaseMachine, p: Presence) -> (u64, Step) {
        for n in 1..1000 {
            let s = m.tick(p);
            if s != Step::Wait {
                return (n, s);
            }
        }
        panic!("waited forever in {:?}", m.phase());
    }

    #[test]
    fn a_run_of_two_trials_from_lobby_to_finished() {
        let mut m = machine(2, 0);
        assert_eq!(m.tick(HERE), Step::LobbyFilled);
        m.begin_countdown();
        assert_eq!((m.phase(), m.ticks_left()), (Phase::Countdown, Some(3)));
        assert_eq!(until_not_wait(&mut m, HERE), (3, Step::Started));
        assert_eq!(m.phase(), Phase::Running);
        assert_eq!(m.tick(HERE), Step::Run);
        assert!(!m.trial_ended(), "no break configured");
        assert_eq!((m.phase(), m.ticks_left()), (Phase::InterTrial, Some(2)));
        assert_eq!(until_not_wait(&mut m, HERE), (2, Step::NextTrial));
        assert_eq!(m.run_pos(), 1);
        m.begin_countdown();
        assert_eq!(until_not_wait(&mut m, HERE), (3, Step::Started));
        m.trial_ended();
        assert_eq!(until_not_wait(&mut m, HERE), (2, Step::End(Ending::AllTrialsDone)));
        assert_eq!(m.phase(), Phase::Finished);
        assert_eq!(m.tick(HERE), Step::Done);
    }

    #[test]
    fn repeat_runs_on_after_the_last_trial() {
        let mut m = PhaseMachine::new(Schedule { n_trials: 1, repeat: true, break_every: 0 }, T);
        m.tick(HERE);
        m.begin_countdown();
        until_not_wait(&mut m, HERE);
        m.trial_ended();
        assert_eq!(until_not_wait(&mut m, HERE).1, Step::NextTrial);
        assert_eq!(m.run_pos(), 1);
    }

    #[test]
    fn a_long_break_every_n_trials_but_not_after_the_last() {
        let mut m = machine(4, 2);
        m.tick(HERE);
        let mut breaks = vec![];
        loop {
            m.begin_countdown();
            until_not_wait(&mut m, HERE);
            let is_break = m.trial_ended();
            breaks.push((is_break, m.ticks_left()));
            if until_not_wait(&mut m, HERE).1 != Step::NextTrial {
                break;
            }
        }
        assert_eq!(breaks, [(false, Some(2)), (true, Some(5)), (false, Some(2)), (false, Some(2))]);
    }

    #[test]
    fn a_dropout_pauses_and_the_return_resumes_with_what_was_left() {
        let mut m = machine(3, 0);
        m.tick(HERE);
        m.begin_countdown();
        m.tick(HERE); // 2 ticks of countdown left
        assert!(m.seat_left());
        assert_eq!((m.phase(), m.ticks_left()), (Phase::Paused, Some(4)));
        assert!(m.trial_in_progress());
        assert_eq!(m.tick(ALONE), Step::Wait);
        assert!(m.all_back());
        assert_eq!((m.phase(), m.ticks_left()), (Phase::Countdown, Some(2)), "the countdown goes on where it stopped");
        assert!(!m.all_back(), "not paused any more");
        // During the trial and the break too.
        until_not_wait(&mut m, HERE);
        assert!(m.seat_left());
        assert!(m.all_back());
        assert_eq!(m.phase(), Phase::Running);
        m.trial_ended();
        assert!(m.seat_left(), "a break pauses too");
        assert!(m.all_back());
        assert_eq!(m.phase(), Phase::InterTrial);
    }

    #[test]
    fn nothing_pauses_in_the_lobby_or_twice() {
        let mut m = machine(1, 0);
        assert!(!m.seat_left(), "the lobby waits anyway");
        assert_eq!(m.phase(), Phase::Lobby);
        m.tick(HERE);
        m.begin_countdown();
        assert!(m.seat_left());
        m.tick(ALONE);
        assert!(!m.seat_left(), "a second dropout does not restart the grace window");
        assert_eq!(m.ticks_left(), Some(3));
    }

    #[test]
    fn after_the_grace_window_a_room_can_go_on_to_its_next_trial() {
        let mut m = PhaseMachine::new(Schedule { n_trials: 3, repeat: false, break_every: 0 }, T);
        until_not_wait(&mut m, HERE);
        m.begin_countdown();
        until_not_wait(&mut m, HERE);
        assert!(m.seat_left());
        assert_eq!(until_not_wait(&mut m, ALONE), (4, Step::End(Ending::GraceExpired)));
        m.go_on_after_grace();
        assert_eq!(m.phase(), Phase::InterTrial);
        assert_eq!(until_not_wait(&mut m, HERE), (2, Step::NextTrial));
        assert_eq!(m.run_pos(), 1, "the interrupted trial is not run again: the next one is");
        // A pause during a break: after the grace window the break goes on where it was.
        m.begin_countdown();
        until_not_wait(&mut m, HERE);
        m.trial_ended();
        m.tick(HERE);
        assert!(m.seat_left());
        assert_eq!(until_not_wait(&mut m, ALONE), (4, Step::End(Ending::GraceExpired)));
        m.go_on_after_grace();
        assert_eq!(until_not_wait(&mut m, HERE), (1, Step::NextTrial), "what was left of the break");
    }

    #[test]
    fn grace_expires_and_ends_the_room_interrupting_the_trial() {
        let mut m = machine(3, 0);
        m.tick(HERE);
        m.begin_countdown();
        until_not_wait(&mut m, HERE);
        let was = m.trial_in_progress();
        m.seat_left();
        assert_eq!(until_not_wait(&mut m, ALONE), (4, Step::End(Ending::GraceExpired)));
        assert!(Ending::GraceExpired.interrupts(was));
        assert_eq!(m.phase(), Phase::Finished);
    }

    #[test]
    fn a_lobby_that_does_not_fill_times_out() {
        let mut m = machine(1, 0);
        assert_eq!(until_not_wait(&mut m, ALONE), (10, Step::End(Ending::LobbyTimeout)));
        assert!(!Ending::LobbyTimeout.interrupts(false));
    }

    #[test]
    fn an_unwatched_room_is_abandoned_but_not_from_the_lobby() {
        let mut m = machine(1, 0);
        for _ in 0..9 {
            assert_eq!(m.tick(NOBODY), Step::Wait, "the lobby has its own timeout");
        }
        let mut m = PhaseMachine::new(Schedule { n_trials: 5, repeat: false, break_every: 0 }, Timings { grace: 100, ..T });
        m.tick(HERE);
        m.begin_countdown();
        until_not_wait(&mut m, HERE);
        m.seat_left();
        // Someone connected in between starts the count again.
        for _ in 0..5 {
            assert_eq!(m.tick(NOBODY), Step::Wait);
        }
        assert_eq!(m.tick(ALONE), Step::Wait);
        let was = m.trial_in_progress();
        assert_eq!(until_not_wait(&mut m, NOBODY), (6, Step::End(Ending::Abandoned)));
        assert!(Ending::Abandoned.interrupts(was));
    }

    #[test]
    fn shutdown_interrupts_only_a_trial_in_progress() {
        let mut m = machine(2, 0);
        assert!(!m.trial_in_progress());
        m.tick(HERE);
        m.begin_countdown();
        assert!(m.trial_in_progress());
        until_not_wait(&mut m, HERE);
        m.trial_ended();
        assert!(!m.trial_in_progress(), "between trials");
        assert!(Ending::ServerShutdown.interrupts(true) && !Ending::ServerShutdown.interrupts(false));
        assert_eq!(m.end(Ending::ServerShutdown), Step::End(Ending::ServerShutdown));
        assert_eq!(m.tick(HERE), Step::Done);
    }
}
