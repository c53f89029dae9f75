//! The participant flow's rules: the steps and which follows which, what each step's
//! answer must be, and what one participant goes through (their [`Plan`]: rooms, partner,
//! lobby). Pure: `http::participants` reads and writes the records (`db::participants`),
//! opens the rooms these rules ask for, and answers.

use crate::core::content::{Codes, Content, ContentFile, Design};
use crate::core::rooms::{BlockInfo, RoomRequest};
use crate::core::studies::{Assignment, StudyFile};
use serde::Serialize;

/// The steps, in order.
pub const STEPS: [&str; 9] =
    ["consent", "demographics", "instructions", "controls", "practice", "lobby", "trials", "debrief", "done"];

/// The debrief's comments are kept up to this many characters (the rest is dropped).
pub const MAX_COMMENTS: usize = 4000;

/// What a participant goes through (the study design of the flow).
#[derive(Clone, Debug, Serialize)]
pub struct FlowConfig {
    /// Name stored with each participant.
    pub name: String,
    /// What participants read and answer (texts, questions, codes, contact); what it
    /// leaves out has the built-in defaults.
    pub content: ContentFile,
    /// The practice room (solo).
    pub practice: RoomRequest,
    /// The paired room; `kind` is set to `human-human` when a partner is found.
    pub trials: RoomRequest,
    /// How long the lobby waits for a partner, s.
    pub lobby_timeout_s: f64,
    /// What happens then: `aa` (play with an artificial partner) or `end`.
    pub lobby_fallback: String,
    /// Where to send Prolific participants at the end (`{code}` is replaced); wins over
    /// `content.redirect`.
    pub redirect: Option<String>,
}

impl FlowConfig {
    /// The flow of `corral serve` without a study: a short practice alone, then three
    /// paired trials of iniExperimentC (an SCA partner if nobody comes within 60 s).
    pub fn demo() -> Self {
        let room = |kind: &str, conditions: &str, trials: &str| RoomRequest {
            kind: kind.into(),
            conditions: Some(conditions.into()),
            trials: Some(trials.into()),
            countdown_s: Some(3.0),
            inter_trial_s: Some(4.0),
            ..RoomRequest::default()
        };
        Self {
            name: "demo".into(),
            content: ContentFile {
                default_questions: true,
                minutes: Some(10),
                codes: Codes {
                    completed: Some("CORRAL-DONE".into()),
                    no_partner: Some("CORRAL-NOPARTNER".into()),
                    interrupted: Some("CORRAL-INTERRUPTED".into()),
                    ..Codes::default()
                },
                ..ContentFile::default()
            },
            practice: room("solo", "iniExperimentA", "1-2"),
            trials: RoomRequest {
                break_every: Some(2),
                break_s: Some(10.0),
                ..room("human-aa", "iniExperimentC-HumanAA-HumanPlayer1", "7-9")
            },
            lobby_timeout_s: 60.0,
            lobby_fallback: "aa".into(),
            redirect: None,
        }
    }
}

/// What one participant goes through: the server's demo flow, or their study and
/// session assignment.
#[derive(Clone, Debug)]
pub struct Plan {
    /// Texts, questions, codes and redirects, defaults filled in.
    pub content: Content,
    /// One room per solo block, in order.
    pub solo: Vec<RoomRequest>,
    /// One room per paired block, in order (the kind is set when the partner is known).
    pub paired: Vec<RoomRequest>,
    /// `human` (the lobby pairs arrivals) or `aa`.
    pub partner: String,
    /// The session's AA policy (its between-subjects condition).
    pub aa_policy: String,
    pub lobby_timeout_s: f64,
    pub lobby_fallback: String,
    /// Player 1 and 2 swapped.
    pub swap: bool,
}

/// Block `index` of `s` as a room request: its conditions and trials (`ids`, in the
/// session's order), the study's timings and model.
pub fn block_room(s: &StudyFile, index: usize, kind: &str, conditions: &str, ids: &[u32]) -> RoomRequest {
    let b = &s.blocks[index];
    RoomRequest {
        block: Some(BlockInfo { index: index as u32, name: b.name.clone(), kind: b.kind.clone() }),
        kind: kind.into(),
        conditions: Some(conditions.into()),
        trials: Some(ids.iter().map(u32::to_string).collect::<Vec<_>>().join(",")),
        time_limit_s: b.time_limit_s,
        countdown_s: Some(s.countdown_s),
        inter_trial_s: Some(s.inter_trial_s),
        break_every: Some(s.break_every),
        break_s: Some(s.break_s),
        profile: s.profile.clone(),
        parameters: (!s.parameters.is_empty()).then(|| s.parameters.clone()),
        on_partner_lost: b.on_partner_lost.clone(),
        pause_when_hidden: Some(b.pause_when_hidden),
        cow_markers: Some(b.cow_markers),
        readable_cows: Some(b.readable_cows),
        attention: Some(s.attention.clone()),
        ..RoomRequest::default()
    }
}

/// What follows a finished practice or paired room.
#[derive(Clone, Debug, PartialEq)]
pub enum Next {
    /// Another solo block: `step` stays `practice`.
    Solo { block: usize, room: RoomRequest },
    /// The solo blocks are done: the lobby finds the partner of the paired blocks.
    Lobby,
    /// The next paired block (for both of a human pair at once, or with the AA again).
    Paired { block: usize, room: RoomRequest },
    /// Nothing follows: the session ends with this outcome (and the debrief comes next).
    Finish(&'static str),
}

/// How a room ended, for its participants.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RoomEnd {
    /// Every trial was run: [`Plan::after_room`] says what comes next.
    Done,
    /// A seat was left empty (the grace ran out, the lobby did not fill, nobody
    /// watched): who was away decides the outcome ([`absence_outcome`]).
    Absence,
    /// Anything else (the server stopped, an admin closed it): `interrupted`.
    Interrupted,
}

/// What the lobby does with a participant nobody was paired with (yet).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Alone {
    /// Waits on.
    Wait,
    /// Plays the paired blocks with the session's AA.
    WithAa,
    /// The session ends: `no_partner`.
    NoPartner,
}

impl Plan {
    /// The plan of the server's own flow.
    pub fn from_demo(f: &FlowConfig) -> Self {
        let mut content = f.content.clone();
        if f.redirect.is_some() {
            content.redirect = f.redirect.clone();
        }
        let design = Design::Human { aa_fallback: f.lobby_fallback == "aa" };
        let minutes = content.minutes.unwrap_or(10);
        Plan {
            content: content.resolve(design, minutes, f.lobby_timeout_s),
            solo: vec![RoomRequest {
                block: Some(BlockInfo { index: 0, name: "practice".into(), kind: "practice".into() }),
                ..f.practice.clone()
            }],
            paired: vec![RoomRequest {
                block: Some(BlockInfo { index: 1, name: "trials".into(), kind: "test".into() }),
                ..f.trials.clone()
            }],
            partner: "human".into(),
            aa_policy: f.trials.policy.clone().unwrap_or_else(|| "sca".into()),
            lobby_timeout_s: f.lobby_timeout_s,
            lobby_fallback: f.lobby_fallback.clone(),
            swap: false,
        }
    }

    /// The plan of study `s` for the session assigned `a`.
    pub fn from_study(s: &StudyFile, a: &Assignment) -> Self {
        let mut solo = Vec::new();
        let mut paired = Vec::new();
        for (i, (b, (file, ids))) in s.blocks.iter().zip(&a.blocks).enumerate() {
            let r = block_room(s, i, if b.mode == "solo" { "solo" } else { "human-human" }, file, ids);
            if b.mode == "solo" { solo.push(r) } else { paired.push(r) }
        }
        Plan {
            content: s.content(),
            solo,
            paired,
            partner: s.partner.clone(),
            aa_policy: a.aa_condition.and_then(|i| s.aa_conditions.get(i)).map_or_else(|| "sca".into(), |c| c.policy.clone()),
            lobby_timeout_s: s.lobby_timeout_s,
            lobby_fallback: s.lobby_fallback.clone(),
            swap: a.swap,
        }
    }

    /// Paired block `i` as a room: with a person, or with the session's AA.
    pub fn paired_room(&self, i: usize, with_aa: bool) -> Option<RoomRequest> {
        let mut r = self.paired.get(i)?.clone();
        let file = r.conditions.clone().unwrap_or_default();
        if with_aa {
            r.kind = "human-aa".into();
            r.policy = Some(self.aa_policy.clone());
            if !file.contains("HumanAA") && file.starts_with("iniExperimentC") {
                r.conditions = Some(format!("iniExperimentC-HumanAA-HumanPlayer{}", if self.swap { 2 } else { 1 }));
            }
        } else {
            r.kind = "human-human".into();
            r.policy = None;
            if file.contains("HumanAA") {
                r.conditions = Some("iniExperimentC".into());
            }
        }
        Some(r)
    }

    /// The AA that goes on in paired block `i` for a participant whose partner was lost
    /// for good: the latest `on_partner_lost` policy of that block or one before it.
    pub fn partner_lost_policy(&self, i: usize) -> Option<String> {
        self.paired.iter().take(i + 1).rev().find_map(|r| r.on_partner_lost.clone().filter(|p| p.trim() != "end"))
    }

    /// The steps this participant goes through, in order.
    pub fn steps(&self) -> Vec<&'static str> {
        STEPS
            .iter()
            .copied()
            .filter(|s| match *s {
                "demographics" => !self.content.questions.is_empty(),
                "practice" => !self.solo.is_empty(),
                "lobby" | "trials" => !self.paired.is_empty(),
                _ => true,
            })
            .collect()
    }

    /// The step after "I agree": the questionnaire, or (without one) the instructions.
    pub fn after_consent(&self) -> &'static str {
        if self.content.questions.is_empty() { "instructions" } else { "demographics" }
    }

    /// What follows the room of block `block` of `step` (`practice`, else the paired
    /// blocks) once it ran all its trials; `with_aa`: the participant has no human
    /// partner.
    pub fn after_room(&self, step: &str, block: usize, with_aa: bool) -> Next {
        let next = block + 1;
        if step == "practice" {
            if let Some(room) = self.solo.get(next) {
                return Next::Solo { block: next, room: room.clone() };
            }
            if self.paired.is_empty() {
                return Next::Finish("completed");
            }
            return Next::Lobby;
        }
        match self.paired_room(next, with_aa) {
            Some(room) => Next::Paired { block: next, room },
            None => Next::Finish("completed"),
        }
    }

    /// Whether the lobby looks for a person (else the paired blocks are with the AA at once).
    pub fn pairs_people(&self) -> bool {
        self.partner != "aa"
    }

    /// The lobby's move for a participant who has waited `waited_s` with nobody to pair with.
    pub fn alone_in_lobby(&self, waited_s: f64) -> Alone {
        let with_aa_now = !self.pairs_people();
        if !with_aa_now && waited_s < self.lobby_timeout_s {
            Alone::Wait
        } else if with_aa_now || self.lobby_fallback == "aa" {
            Alone::WithAa
        } else {
            Alone::NoPartner
        }
    }

    /// The endings a participant of this plan can reach, as the debrief shows them.
    pub fn endings(&self) -> Vec<&'static str> {
        let mut endings = vec!["completed"];
        if !self.paired.is_empty() && self.partner == "human" {
            if self.lobby_fallback == "end" {
                endings.push("no_partner");
            }
            endings.push("partner_lost");
        }
        endings.extend(["disconnected", "interrupted"]);
        endings
    }
}

/// How a room that `reason` ended (its `end_reason`) ended for its participants.
pub fn room_end(reason: Option<&str>) -> RoomEnd {
    match reason {
        Some("all_trials_done") => RoomEnd::Done,
        Some("grace_expired" | "lobby_timeout" | "abandoned") => RoomEnd::Absence,
        _ => RoomEnd::Interrupted,
    }
}

/// The outcome of a room ended by an empty seat, for a participant: their partner did
/// not come back (`partner_lost`: they were connected and the room had another person),
/// or they did not (`disconnected`).
pub fn absence_outcome(me_connected: bool, human_seats: i64) -> &'static str {
    if me_connected && human_seats > 1 { "partner_lost" } else { "disconnected" }
}

/// Whether herder `herder` was connected at the end, from a room's seat events in order
/// (`(kind, data)`: `seat_connected`, `seat_reconnected` or `seat_disconnected`, with
/// `{"herder": n}`); never connected: false.
pub fn connected_at_end<'a>(herder: i64, events: impl IntoIterator<Item = (&'a str, &'a str)>) -> bool {
    let mut connected = false;
    for (kind, data) in events {
        let v: serde_json::Value = serde_json::from_str(data).unwrap_or_default();
        if v["herder"].as_i64() == Some(herder) {
            connected = kind != "seat_disconnected";
        }
    }
    connected
}

/// The seats of a pair, player 1 first: `first`'s, unless the session swaps them.
pub fn pair_seats(first: i64, second: i64, swap: bool) -> (i64, i64) {
    if swap { (second, first) } else { (first, second) }
}

/// A step's answer (but the questionnaire's: `{"step": "demographics", "<question id>": answer, ...}`).
pub use corral_protocol::http::StepAnswer;

/// What a participant sent.
#[derive(Debug)]
pub enum Answer {
    Step(StepAnswer),
    /// The questionnaire's answers by question id.
    Questions(serde_json::Map<String, serde_json::Value>),
}

/// Reads an answer: the questionnaire's keys are its question ids, every other step's
/// fields are fixed.
pub fn parse_answer(v: serde_json::Value) -> Result<Answer, String> {
    if v.get("step").and_then(serde_json::Value::as_str) == Some("demographics") {
        let mut m = v.as_object().cloned().unwrap_or_default();
        m.remove("step");
        return Ok(Answer::Questions(m));
    }
    serde_json::from_value::<StepAnswer>(v).map(Answer::Step).map_err(|e| e.to_string())
}

/// An answer that may be stored, and what it stores.
#[derive(Debug, PartialEq)]
pub enum Accepted {
    /// Another language (at any step).
    Language(String),
    /// "I do not agree": the session ends (`declined`), nothing taken.
    Declined,
    /// "I agree": the place and the assignment are taken, then [`Plan::after_consent`].
    Consented,
    /// The questionnaire's answers as stored (question order); the instructions next.
    Demographics(serde_json::Value),
    /// The instructions were read: the controls check next.
    Instructions,
    /// The controls check passed: practice (or the lobby) next.
    Controls,
    /// The last page's comments (at most [`MAX_COMMENTS`] characters): done.
    Debrief { comments: Option<String> },
}

/// Why an answer is refused.
#[derive(Debug, PartialEq)]
pub enum Refused {
    /// It is not the current step's: the participant is at this step (409 `stale_step`).
    Stale(String),
    /// It is not valid (400 `bad_answer`).
    Bad(String),
    /// The controls check was not passed (400 `controls`).
    Controls(String),
}

/// Checks `answer` from a participant at `step` whose pages are `content`.
pub fn check_answer(content: &Content, step: &str, answer: Answer) -> Result<Accepted, Refused> {
    let at = |want: &str| if step == want { Ok(()) } else { Err(Refused::Stale(step.to_string())) };
    match answer {
        Answer::Step(StepAnswer::Language { language }) => {
            if !content.languages.contains(&language) {
                return Err(Refused::Bad(format!("language must be one of {}", content.languages.join(", "))));
            }
            Ok(Accepted::Language(language))
        }
        Answer::Step(StepAnswer::Consent { agree }) => {
            at("consent")?;
            Ok(if agree { Accepted::Consented } else { Accepted::Declined })
        }
        Answer::Questions(answers) => {
            at("demographics")?;
            content.check_answers(&answers).map(Accepted::Demographics).map_err(Refused::Bad)
        }
        Answer::Step(StepAnswer::Instructions) => {
            at("instructions")?;
            Ok(Accepted::Instructions)
        }
        Answer::Step(StepAnswer::Controls { keys, mouse_moved }) => {
            at("controls")?;
            check_controls(&keys, mouse_moved).map_err(Refused::Controls)?;
            Ok(Accepted::Controls)
        }
        Answer::Step(StepAnswer::Debrief { comments }) => {
            at("debrief")?;
            Ok(Accepted::Debrief { comments: comments.map(|c| c.chars().take(MAX_COMMENTS).collect()) })
        }
    }
}

/// The controls check: W, A, S and D pressed (by position: `KeyW`, what the browser
/// calls W's place, or the QWERTY letter) and the mouse moved.
pub fn check_controls(keys: &[String], mouse_moved: bool) -> Result<(), String> {
    let pressed: Vec<String> = keys.iter().map(|k| k.strip_prefix("Key").unwrap_or(k).to_ascii_lowercase()).collect();
    let missing: Vec<&str> = ["w", "a", "s", "d"].into_iter().filter(|k| !pressed.iter().any(|x| x == k)).collect();
    if !missing.is_empty() || !mouse_moved {
        return Err(format!("controls check not passed: keys missing {missing:?}, mouse moved: {mouse_moved}"));
    }
    Ok(())
}

/// What an arrival's Prolific ids must be (when given): 1 to 64 of a-z, A-Z, 0-9, `-`, `_`.
pub const BAD_IDS: &str = "PROLIFIC_PID, STUDY_ID and SESSION_ID must be short alphanumeric ids";

/// Checks an arrival's Prolific ids (`PROLIFIC_PID`, `STUDY_ID`, `SESSION_ID`).
pub fn check_entry_ids(ids: [Option<&str>; 3]) -> Result<(), &'static str> {
    let valid = |s: Option<&str>| {
        s.is_none_or(|v| !v.is_empty() && v.len() <= 64 && v.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_'))
    };
    if ids.into_iter().all(valid) { Ok(()) } else { Err(BAD_IDS) }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A study of `blocks` (TOML `[[blocks]]` tables), with `head` before them.
    fn study(head: &str, blocks: &[(&str, &str)]) -> StudyFile {
        let mut t = format!("name = \"test\"\nseed = 1\n{head}\n");
        for (i, (kind, mode)) in blocks.iter().enumerate() {
            let conditions = if *mode == "solo" { "iniExperimentA" } else { "iniExperimentC" };
            t += &format!(
                "[[blocks]]\nname = \"b{i}\"\nkind = \"{kind}\"\nmode = \"{mode}\"\nconditions = \"{conditions}\"\ntrials = \"1-2\"\n"
            );
        }
        StudyFile::parse("test.toml", &t).unwrap()
    }

    fn plan(s: &StudyFile, k: u32) -> Plan {
        Plan::from_study(s, &s.assignment(k))
    }

    const SCA: &str = "[[aa_conditions]]\nname = \"sca\"\npolicy = \"sca\"\n";
    const AA: &str = concat!("partner = \"aa\"\n", "[[aa_conditions]]\nname = \"sca\"\npolicy = \"sca\"\n");
    const HUMAN_THEN_END: &str = "lobby_fallback = \"end\"\nlobby_timeout_s = 30\n";

    #[test]
    fn a_solo_study_has_no_lobby_and_ends_after_its_last_block() {
        let p = plan(&study("", &[("practice", "solo"), ("test", "solo")]), 0);
        assert_eq!(p.steps(), ["consent", "demographics", "instructions", "controls", "practice", "debrief", "done"]);
        assert_eq!(p.after_consent(), "demographics");
        match p.after_room("practice", 0, true) {
            Next::Solo { block: 1, room } => {
                assert_eq!(room.kind, "solo");
                assert_eq!(room.block.unwrap().name, "b1");
            }
            other => panic!("after the first solo block: {other:?}"),
        }
        assert_eq!(p.after_room("practice", 1, true), Next::Finish("completed"));
    }

    #[test]
    fn a_paired_study_goes_from_practice_to_the_lobby_then_block_by_block() {
        let p = plan(&study(HUMAN_THEN_END, &[("practice", "solo"), ("test", "paired"), ("test", "paired")]), 0);
        assert_eq!(
            p.steps(),
            ["consent", "demographics", "instructions", "controls", "practice", "lobby", "trials", "debrief", "done"]
        );
        assert_eq!(p.after_room("practice", 0, true), Next::Lobby);
        // A human pair's next block is with each other; alone it is with the AA.
        match p.after_room("trials", 0, false) {
            Next::Paired { block: 1, room } => {
                assert_eq!(room.kind, "human-human");
                assert_eq!(room.policy, None);
                assert_eq!(room.block.unwrap().index, 2);
            }
            other => panic!("after the first paired block: {other:?}"),
        }
        match p.after_room("trials", 0, true) {
            Next::Paired { block: 1, room } => assert_eq!(room.kind, "human-aa"),
            other => panic!("after the first paired block, with the AA: {other:?}"),
        }
        assert_eq!(p.after_room("trials", 1, false), Next::Finish("completed"));
        assert_eq!(p.endings(), ["completed", "no_partner", "partner_lost", "disconnected", "interrupted"]);
    }

    #[test]
    fn without_practice_there_is_no_practice_step() {
        let p = plan(&study(AA, &[("test", "paired")]), 0);
        assert_eq!(p.steps(), ["consent", "demographics", "instructions", "controls", "lobby", "trials", "debrief", "done"]);
        // With an AA partner nobody is lost or missing.
        assert_eq!(p.endings(), ["completed", "disconnected", "interrupted"]);
    }

    #[test]
    fn without_a_questionnaire_consent_leads_to_the_instructions() {
        let p = plan(&study("default_questions = false", &[("practice", "solo")]), 0);
        assert_eq!(p.steps(), ["consent", "instructions", "controls", "practice", "debrief", "done"]);
        assert_eq!(p.after_consent(), "instructions");
    }

    #[test]
    fn the_demo_flow_goes_through_every_step() {
        let p = Plan::from_demo(&FlowConfig::demo());
        assert_eq!(p.steps(), STEPS);
        assert_eq!(p.after_room("practice", 0, true), Next::Lobby);
        assert_eq!(p.after_room("trials", 0, true), Next::Finish("completed"));
    }

    #[test]
    fn a_block_s_room_carries_the_study_s_attention_thresholds_and_pause_when_hidden() {
        let text = crate::core::studies::SHIPPED[4].1.replace("trials = \"7-24\"", "trials = \"7-24\"\npause_when_hidden = true")
            + "\n[attention]\nmax_idle_s = 8\n";
        let s = StudyFile::parse("x.toml", &text).unwrap();
        for (i, b) in s.blocks.iter().enumerate() {
            let room = block_room(&s, i, "human-aa", &b.conditions.replace("{player}", "1"), &[7, 8]);
            assert_eq!(room.pause_when_hidden, Some(b.trials == "7-24"), "{}", b.name);
            assert_eq!(room.attention.as_ref().map(|a| a.max_idle_s), Some(8.0));
        }
    }

    #[test]
    fn the_aa_partner_plays_the_sessions_policy_and_player_file() {
        let s = study(AA, &[("test", "paired")]);
        let k = (0..8).find(|&k| s.assignment(k).swap).expect("a swapped session");
        let r = plan(&s, k).paired_room(0, true).unwrap();
        assert_eq!(r.kind, "human-aa");
        assert_eq!(r.policy.as_deref(), Some("sca"));
        assert_eq!(r.conditions.as_deref(), Some("iniExperimentC-HumanAA-HumanPlayer2"));
        let r = plan(&s, 0).paired_room(0, false).unwrap();
        assert_eq!((r.kind.as_str(), r.conditions.as_deref()), ("human-human", Some("iniExperimentC")));
        assert!(plan(&s, 0).paired_room(1, true).is_none());
    }

    #[test]
    fn the_lobby_waits_then_falls_back() {
        let aa = plan(&study(AA, &[("test", "paired")]), 0);
        assert!(!aa.pairs_people());
        assert_eq!(aa.alone_in_lobby(0.0), Alone::WithAa);
        let human = plan(&study(&format!("lobby_timeout_s = 30\n{SCA}"), &[("test", "paired")]), 0);
        assert!(human.pairs_people());
        assert_eq!(human.alone_in_lobby(29.9), Alone::Wait);
        assert_eq!(human.alone_in_lobby(30.0), Alone::WithAa);
        let end = plan(&study(HUMAN_THEN_END, &[("test", "paired")]), 0);
        assert_eq!(end.alone_in_lobby(29.9), Alone::Wait);
        assert_eq!(end.alone_in_lobby(30.0), Alone::NoPartner);
    }

    #[test]
    fn how_a_room_ended_decides_the_outcome() {
        assert_eq!(room_end(Some("all_trials_done")), RoomEnd::Done);
        for r in ["grace_expired", "lobby_timeout", "abandoned"] {
            assert_eq!(room_end(Some(r)), RoomEnd::Absence, "{r}");
        }
        for r in ["admin_ended", "server_shutdown", "store_unavailable"] {
            assert_eq!(room_end(Some(r)), RoomEnd::Interrupted, "{r}");
        }
        assert_eq!(room_end(None), RoomEnd::Interrupted);
        assert_eq!(absence_outcome(true, 2), "partner_lost");
        assert_eq!(absence_outcome(true, 1), "disconnected");
        assert_eq!(absence_outcome(false, 2), "disconnected");
        let events = [
            ("seat_connected", r#"{"herder": 0}"#),
            ("seat_connected", r#"{"herder": 1}"#),
            ("seat_disconnected", r#"{"herder": 1}"#),
        ];
        assert!(connected_at_end(0, events));
        assert!(!connected_at_end(1, events));
        assert!(connected_at_end(1, [events[2], ("seat_reconnected", r#"{"herder": 1}"#)]));
        assert!(!connected_at_end(2, events));
        assert_eq!(pair_seats(3, 7, false), (3, 7));
        assert_eq!(pair_seats(3, 7, true), (7, 3));
    }

    fn demo() -> Content {
        Plan::from_demo(&FlowConfig::demo()).content
    }

    fn answer(v: serde_json::Value) -> Answer {
        parse_answer(v).unwrap()
    }

    fn questionnaire(pairs: serde_json::Value) -> Answer {
        let mut v = pairs;
        v["step"] = "demographics".into();
        answer(v)
    }

    #[test]
    fn an_answer_for_another_step_is_stale() {
        let c = demo();
        let consent = || answer(serde_json::json!({"step": "consent", "agree": true}));
        assert_eq!(check_answer(&c, "instructions", consent()), Err(Refused::Stale("instructions".into())));
        assert_eq!(check_answer(&c, "consent", consent()), Ok(Accepted::Consented));
        assert_eq!(
            check_answer(&c, "consent", answer(serde_json::json!({"step": "consent", "agree": false}))),
            Ok(Accepted::Declined)
        );
        let read = || answer(serde_json::json!({"step": "instructions"}));
        assert_eq!(check_answer(&c, "controls", read()), Err(Refused::Stale("controls".into())));
        assert_eq!(check_answer(&c, "instructions", read()), Ok(Accepted::Instructions));
        let q = || questionnaire(serde_json::json!({"age": 30, "gender": "female", "handedness": "left", "gaming": "never"}));
        assert_eq!(check_answer(&c, "consent", q()), Err(Refused::Stale("consent".into())));
        assert!(matches!(check_answer(&c, "demographics", q()), Ok(Accepted::Demographics(_))));
        let debrief = answer(serde_json::json!({"step": "debrief", "comments": "ok"}));
        assert_eq!(check_answer(&c, "done", debrief), Err(Refused::Stale("done".into())));
        // A language may change at any step, to one the study has.
        let lang = |l: &str| answer(serde_json::json!({"step": "language", "language": l}));
        assert_eq!(check_answer(&c, "trials", lang("en")), Ok(Accepted::Language("en".into())));
        assert_eq!(check_answer(&c, "trials", lang("fr")), Err(Refused::Bad("language must be one of en".into())));
    }

    #[test]
    fn the_questionnaire_refuses_unknown_missing_and_out_of_range_answers() {
        let c = demo();
        let check = |v: serde_json::Value| check_answer(&c, "demographics", questionnaire(v));
        let all = serde_json::json!({"age": "30", "gender": "female", "handedness": "left", "gaming": "never"});
        let Ok(Accepted::Demographics(stored)) = check(all.clone()) else { panic!("a whole questionnaire") };
        assert_eq!(stored, serde_json::json!({"age": 30, "gender": "female", "handedness": "left", "gaming": "never"}));
        let with = |k: &str, v: serde_json::Value| {
            let mut a = all.clone();
            a[k] = v;
            check(a)
        };
        assert_eq!(with("shoe_size", 42.into()), Err(Refused::Bad("unknown question `shoe_size`".into())));
        assert_eq!(with("age", serde_json::Value::Null), Err(Refused::Bad("please answer “Age (years)”".into())));
        assert_eq!(with("age", 17.into()), Err(Refused::Bad("“Age (years)” must be between 18 and 100".into())));
        assert_eq!(with("age", 101.into()), Err(Refused::Bad("“Age (years)” must be between 18 and 100".into())));
        assert_eq!(with("age", 30.5.into()), Err(Refused::Bad("“Age (years)” must be a whole number".into())));
        assert_eq!(with("age", "old".into()), Err(Refused::Bad("“Age (years)” must be a number".into())));
        assert!(
            matches!(with("gender", "robot".into()), Err(Refused::Bad(e)) if e.starts_with("gender must be one of female, male"))
        );
        assert!(matches!(with("age", crate::core::content::PREFER_NOT_TO_SAY.into()), Ok(Accepted::Demographics(_))));
    }

    #[test]
    fn the_controls_check_needs_every_key_and_the_mouse() {
        let c = demo();
        let controls = |keys: &[&str], mouse: bool| {
            check_answer(&c, "controls", answer(serde_json::json!({"step": "controls", "keys": keys, "mouse_moved": mouse})))
        };
        assert_eq!(controls(&["KeyW", "KeyA", "KeyS", "KeyD"], true), Ok(Accepted::Controls));
        assert_eq!(controls(&["w", "A", "s", "KeyD"], true), Ok(Accepted::Controls));
        assert_eq!(
            controls(&["KeyW", "KeyS"], true),
            Err(Refused::Controls(r#"controls check not passed: keys missing ["a", "d"], mouse moved: true"#.into()))
        );
        assert_eq!(
            controls(&["KeyW", "KeyA", "KeyS", "KeyD"], false),
            Err(Refused::Controls("controls check not passed: keys missing [], mouse moved: false".into()))
        );
        // Not the letters elsewhere on the key: `KeyQ` is not A.
        assert!(controls(&["KeyW", "KeyQ", "KeyS", "KeyD"], true).is_err());
    }

    #[test]
    fn comments_are_cut_and_answers_must_have_their_fields() {
        let c = demo();
        let long = "é".repeat(MAX_COMMENTS + 10);
        let Ok(Accepted::Debrief { comments: Some(kept) }) =
            check_answer(&c, "debrief", answer(serde_json::json!({"step": "debrief", "comments": long})))
        else {
            panic!("a long comment is kept, cut")
        };
        assert_eq!(kept.chars().count(), MAX_COMMENTS);
        assert_eq!(
            check_answer(&c, "debrief", answer(serde_json::json!({"step": "debrief"}))),
            Ok(Accepted::Debrief { comments: None })
        );
        // The questionnaire's keys are its ids, without `step`.
        let Answer::Questions(q) = answer(serde_json::json!({"step": "demographics", "age": 30})) else { panic!() };
        assert_eq!(q.keys().collect::<Vec<_>>(), ["age"]);
        assert!(parse_answer(serde_json::json!({"step": "consent"})).unwrap_err().contains("agree"));
        assert!(parse_answer(serde_json::json!({"step": "controls", "keys": []})).unwrap_err().contains("mouse_moved"));
        assert!(parse_answer(serde_json::json!({"step": "lobby"})).is_err());
        assert!(parse_answer(serde_json::json!({"agree": true})).is_err());
    }

    #[test]
    fn prolific_ids_are_short_and_plain() {
        assert_eq!(check_entry_ids([None, None, None]), Ok(()));
        assert_eq!(check_entry_ids([Some("5f3a-b_C9"), Some("s1"), Some("x")]), Ok(()));
        let long = "a".repeat(65);
        for bad in ["", long.as_str(), "a b", "a/b", "ü"] {
            assert_eq!(check_entry_ids([Some("ok"), Some(bad), None]), Err(BAD_IDS), "{bad:?}");
        }
        assert_eq!(check_entry_ids([Some(&long[..64]), None, None]), Ok(()));
    }
}
