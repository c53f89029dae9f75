//! What a participant reads and answers: a study's texts (Markdown, rendered here with
//! raw HTML escaped and only web and mail links kept), its questionnaire, its endings
//! (codes and redirects), its contact and languages, and the words of the pages
//! themselves (buttons, headings, the HUD) — each with a default that suits the study's
//! design when the study file leaves it out. Also the human pages a refused link gets.

use corral_protocol::http::{ChoiceView, QuestionKind, QuestionView};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// A text in one or more languages: `"..."` (the study's first language) or
/// `{ en = "...", fr = "..." }`.
#[derive(Clone, Debug, Serialize, PartialEq)]
#[serde(untagged)]
pub enum Localized {
    One(String),
    Many(BTreeMap<String, String>),
}

impl<'de> Deserialize<'de> for Localized {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Raw {
            One(String),
            Many(BTreeMap<String, String>),
        }
        match Raw::deserialize(d) {
            Ok(Raw::One(s)) => Ok(Localized::One(s)),
            Ok(Raw::Many(m)) => Ok(Localized::Many(m)),
            Err(_) => Err(serde::de::Error::custom(
                "a text is a string, or a table of strings by language: { en = \"...\", fr = \"...\" }",
            )),
        }
    }
}

impl Localized {
    /// The text in `lang`, else in `default` (the study's first language).
    pub fn get<'a>(&'a self, lang: &str, default: &str) -> &'a str {
        match self {
            Localized::One(s) => s,
            Localized::Many(m) => m.get(lang).or_else(|| m.get(default)).map(String::as_str).unwrap_or(""),
        }
    }

    /// The text in the study's first language (or any one given).
    pub fn first(&self) -> &str {
        match self {
            Localized::One(s) => s,
            Localized::Many(m) => m.values().next().map(String::as_str).unwrap_or(""),
        }
    }

    fn en(s: &str) -> Self {
        Localized::One(s.to_string())
    }

    /// Checks the variants against the study's languages: every language given, no other.
    fn check(&self, what: &str, languages: &[String]) -> Result<(), String> {
        let limit = |s: &str| {
            if s.len() > MAX_TEXT_BYTES { Err(format!("{what}: at most {MAX_TEXT_BYTES} bytes")) } else { Ok(()) }
        };
        match self {
            Localized::One(s) => {
                limit(s)?;
                if languages.len() > 1 {
                    return Err(format!(
                        "{what}: the study has languages {}; give it as {{ {} = \"...\" }} with every language",
                        languages.join(", "),
                        languages.iter().map(|l| format!("{l} = \"...\"")).collect::<Vec<_>>().join(", ")
                    ));
                }
            }
            Localized::Many(m) => {
                for (l, s) in m {
                    if !languages.contains(l) {
                        return Err(format!("{what}: language `{l}` is not in the study's languages ({})", languages.join(", ")));
                    }
                    limit(s)?;
                }
                let missing: Vec<&str> = languages.iter().filter(|l| !m.contains_key(*l)).map(String::as_str).collect();
                if !missing.is_empty() {
                    return Err(format!("{what}: no text for {}", missing.join(", ")));
                }
            }
        }
        Ok(())
    }
}

/// Longest text of a study file (one language), bytes.
pub const MAX_TEXT_BYTES: usize = 20_000;

/// The pages' texts a study may give (Markdown). Placeholders: `{minutes}` (the study's
/// duration), `{contact}`, `{seconds}` (the lobby's wait) and, replaced in the browser
/// with the participant's own keyboard layout, `{keys}` (the four movement keys) and
/// `{key_forward}`, `{key_left}`, `{key_back}`, `{key_right}`.
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Texts {
    /// The consent page (information sheet).
    pub consent: Option<Localized>,
    /// Above the questionnaire.
    pub questions: Option<Localized>,
    /// The instructions page.
    pub instructions: Option<Localized>,
    /// The lobby, while a partner is found.
    pub lobby: Option<Localized>,
    /// Shown during the longer breaks between trials (`break_every`).
    #[serde(rename = "break")]
    pub break_: Option<Localized>,
    /// The debrief page (after any ending but a decline).
    pub debrief: Option<Localized>,
    /// After "I do not agree".
    pub declined: Option<Localized>,
    /// All trials done.
    pub completed: Option<Localized>,
    /// The lobby found no partner in time.
    pub no_partner: Option<Localized>,
    /// The partner left and did not come back.
    pub partner_lost: Option<Localized>,
    /// The participant's own connection was away for too long.
    pub disconnected: Option<Localized>,
    /// The server stopped or restarted during the session.
    pub interrupted: Option<Localized>,
}

/// Every ending a participant can have (`participants.outcome`).
pub const ENDINGS: [&str; 6] = ["completed", "declined", "no_partner", "partner_lost", "disconnected", "interrupted"];

/// The keys of [`Texts`], in page order.
pub const TEXT_KEYS: [&str; 12] = [
    "consent",
    "questions",
    "instructions",
    "lobby",
    "break",
    "debrief",
    "declined",
    "completed",
    "no_partner",
    "partner_lost",
    "disconnected",
    "interrupted",
];

impl Texts {
    fn get(&self, key: &str) -> Option<&Localized> {
        match key {
            "consent" => self.consent.as_ref(),
            "questions" => self.questions.as_ref(),
            "instructions" => self.instructions.as_ref(),
            "lobby" => self.lobby.as_ref(),
            "break" => self.break_.as_ref(),
            "debrief" => self.debrief.as_ref(),
            "declined" => self.declined.as_ref(),
            "completed" => self.completed.as_ref(),
            "no_partner" => self.no_partner.as_ref(),
            "partner_lost" => self.partner_lost.as_ref(),
            "disconnected" => self.disconnected.as_ref(),
            "interrupted" => self.interrupted.as_ref(),
            _ => None,
        }
    }
}

/// One option of a choice question: its stored value, and a label per language
/// (default: the value).
#[derive(Clone, Debug, Serialize, PartialEq)]
#[serde(untagged)]
pub enum Choice {
    Value(String),
    Labelled { value: String, label: Localized },
}

impl<'de> Deserialize<'de> for Choice {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Raw {
            Value(String),
            Labelled { value: String, label: Localized },
        }
        match Raw::deserialize(d) {
            Ok(Raw::Value(v)) => Ok(Choice::Value(v)),
            Ok(Raw::Labelled { value, label }) => Ok(Choice::Labelled { value, label }),
            Err(_) => Err(serde::de::Error::custom(
                "an option is a string (its value, shown as it is), or { value = \"...\", label = \"...\" }",
            )),
        }
    }
}

impl Choice {
    pub fn value(&self) -> &str {
        match self {
            Choice::Value(v) | Choice::Labelled { value: v, .. } => v,
        }
    }
}

/// A questionnaire item.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Question {
    /// Its key in the stored answers (`a-z`, `0-9`, `_`).
    pub id: String,
    /// `number`, `choice` or `text`.
    #[serde(rename = "type")]
    pub kind: String,
    /// The question.
    pub label: Localized,
    /// A line under it.
    #[serde(default)]
    pub help: Option<Localized>,
    /// `choice`: the options.
    #[serde(default)]
    pub options: Vec<Choice>,
    /// `number`: bounds.
    #[serde(default)]
    pub min: Option<f64>,
    #[serde(default)]
    pub max: Option<f64>,
    /// `number`: whole numbers only (default true).
    #[serde(default = "yes")]
    pub integer: bool,
    /// `text`: longest answer, characters (default 500).
    #[serde(default)]
    pub max_length: Option<usize>,
    /// Must be answered (default true).
    #[serde(default = "yes")]
    pub required: bool,
    /// Offers "prefer not to say" (stored as that string).
    #[serde(default)]
    pub prefer_not_to_say: bool,
}

fn yes() -> bool {
    true
}

/// What a "prefer not to say" answer is stored as.
pub const PREFER_NOT_TO_SAY: &str = "prefer not to say";

impl Question {
    fn choice(id: &str, label: &str, options: &[&str]) -> Self {
        Question {
            id: id.into(),
            kind: "choice".into(),
            label: Localized::en(label),
            help: None,
            options: options
                .iter()
                .map(|o| {
                    let mut l = o.to_string();
                    l[..1].make_ascii_uppercase();
                    Choice::Labelled { value: o.to_string(), label: Localized::en(&l) }
                })
                .collect(),
            min: None,
            max: None,
            integer: true,
            max_length: None,
            required: true,
            prefer_not_to_say: true,
        }
    }

    /// The thesis' demographic survey: age, gender, handedness, video-game frequency.
    pub fn defaults() -> Vec<Question> {
        vec![
            Question {
                id: "age".into(),
                kind: "number".into(),
                label: Localized::en("Age (years)"),
                help: None,
                options: vec![],
                min: Some(18.0),
                max: Some(100.0),
                integer: true,
                max_length: None,
                required: true,
                prefer_not_to_say: true,
            },
            Question::choice("gender", "Gender", &["female", "male", "non-binary", "other"]),
            Question::choice("handedness", "Handedness", &["left", "right", "ambidextrous"]),
            Question::choice(
                "gaming",
                "How often do you play video games?",
                &["never", "less than monthly", "monthly", "weekly", "daily"],
            ),
        ]
    }

    fn validate(&self, languages: &[String]) -> Result<(), String> {
        let at = format!("question `{}`", self.id);
        let id_ok = !self.id.is_empty()
            && self.id.len() <= 32
            && self.id.chars().all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_')
            && self.id != "step";
        if !id_ok {
            return Err(format!("{at}: an id is 1 to 32 of a-z, 0-9 and _ (and not `step`)"));
        }
        self.label.check(&format!("{at}: label"), languages)?;
        if let Some(h) = &self.help {
            h.check(&format!("{at}: help"), languages)?;
        }
        match self.kind.as_str() {
            "number" => {
                if let (Some(a), Some(b)) = (self.min, self.max)
                    && a > b
                {
                    return Err(format!("{at}: min {a} is above max {b}"));
                }
                if !self.options.is_empty() {
                    return Err(format!("{at}: a number question has no options"));
                }
            }
            "choice" => {
                if self.options.len() < 2 {
                    return Err(format!("{at}: a choice question needs at least two options"));
                }
                let mut seen = std::collections::BTreeSet::new();
                for o in &self.options {
                    let v = o.value();
                    if v.is_empty() || v.len() > 100 {
                        return Err(format!("{at}: an option's value is 1 to 100 characters"));
                    }
                    if !seen.insert(v) {
                        return Err(format!("{at}: option `{v}` is given twice"));
                    }
                    if v == PREFER_NOT_TO_SAY && self.prefer_not_to_say {
                        return Err(format!(
                            "{at}: `{PREFER_NOT_TO_SAY}` is added by prefer_not_to_say = true; do not list it too"
                        ));
                    }
                    if let Choice::Labelled { label, .. } = o {
                        label.check(&format!("{at}: option `{v}`"), languages)?;
                    }
                }
            }
            "text" => {
                if !self.options.is_empty() {
                    return Err(format!("{at}: a text question has no options"));
                }
                if self.max_length.is_some_and(|n| n == 0 || n > 4000) {
                    return Err(format!("{at}: max_length must be in 1..=4000"));
                }
            }
            other => return Err(format!("{at}: type must be `number`, `choice` or `text`, not `{other}`")),
        }
        Ok(())
    }

    /// Checks one answer; returns what is stored (`None`: not answered).
    pub fn answer(&self, v: Option<&serde_json::Value>) -> Result<Option<serde_json::Value>, String> {
        use serde_json::Value;
        let label = self.label.first();
        let v = match v {
            None | Some(Value::Null) => None,
            Some(Value::String(s)) if s.trim().is_empty() => None,
            Some(v) => Some(v),
        };
        let Some(v) = v else {
            return if self.required { Err(format!("please answer “{label}”")) } else { Ok(None) };
        };
        if self.prefer_not_to_say && v.as_str() == Some(PREFER_NOT_TO_SAY) {
            return Ok(Some(Value::String(PREFER_NOT_TO_SAY.into())));
        }
        match self.kind.as_str() {
            "number" => {
                let n = match v {
                    Value::Number(n) => n.as_f64(),
                    Value::String(s) => s.trim().parse::<f64>().ok(),
                    _ => None,
                }
                .filter(|n| n.is_finite())
                .ok_or_else(|| format!("“{label}” must be a number"))?;
                if self.integer && n.fract() != 0.0 {
                    return Err(format!("“{label}” must be a whole number"));
                }
                if self.min.is_some_and(|m| n < m) || self.max.is_some_and(|m| n > m) {
                    let (a, b) = (self.min.map_or("…".into(), |m| m.to_string()), self.max.map_or("…".into(), |m| m.to_string()));
                    return Err(format!("“{label}” must be between {a} and {b}"));
                }
                Ok(Some(if self.integer { Value::from(n as i64) } else { Value::from(n) }))
            }
            "choice" => {
                let s = v.as_str().unwrap_or_default();
                if self.options.iter().any(|o| o.value() == s) {
                    Ok(Some(Value::String(s.into())))
                } else {
                    let mut all: Vec<&str> = self.options.iter().map(Choice::value).collect();
                    if self.prefer_not_to_say {
                        all.push(PREFER_NOT_TO_SAY);
                    }
                    Err(format!("{} must be one of {}", self.id, all.join(", ")))
                }
            }
            _ => {
                let s = v.as_str().ok_or_else(|| format!("“{label}” must be text"))?;
                let max = self.max_length.unwrap_or(500);
                if s.chars().count() > max {
                    return Err(format!("“{label}”: at most {max} characters"));
                }
                Ok(Some(Value::String(s.trim().to_string())))
            }
        }
    }
}

/// Codes per ending; an ending without one shows none (`partner_lost` and `disconnected`
/// default to `interrupted`'s).
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Codes {
    #[serde(default)]
    pub completed: Option<String>,
    #[serde(default)]
    pub declined: Option<String>,
    #[serde(default)]
    pub no_partner: Option<String>,
    #[serde(default)]
    pub partner_lost: Option<String>,
    #[serde(default)]
    pub disconnected: Option<String>,
    #[serde(default)]
    pub interrupted: Option<String>,
}

impl Codes {
    /// The code of `ending`.
    pub fn of(&self, ending: &str) -> Option<&str> {
        let own = match ending {
            "completed" => &self.completed,
            "declined" => &self.declined,
            "no_partner" => &self.no_partner,
            "partner_lost" => &self.partner_lost,
            "disconnected" => &self.disconnected,
            _ => &self.interrupted,
        };
        own.as_deref().or(match ending {
            "partner_lost" | "disconnected" => self.interrupted.as_deref(),
            _ => None,
        })
    }

    fn validate(&self) -> Result<(), String> {
        for e in ENDINGS {
            let own = match e {
                "completed" => &self.completed,
                "declined" => &self.declined,
                "no_partner" => &self.no_partner,
                "partner_lost" => &self.partner_lost,
                "disconnected" => &self.disconnected,
                _ => &self.interrupted,
            };
            if let Some(c) = own
                && (c.is_empty() || c.len() > 64 || !c.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_'))
            {
                return Err(format!("completion_codes.{e}: a code is 1 to 64 of A-Z, a-z, 0-9, - and _"));
            }
        }
        Ok(())
    }
}

/// The words of the pages themselves, in English; a study gives other languages (or
/// other words) in `[strings]`. `{…}` are filled in where shown.
pub const STRINGS: &[(&str, &str)] = &[
    ("progress", "Step {n} of {total}"),
    ("continue", "Continue"),
    ("consent_title", "Consent"),
    ("agree_label", "I have read the information above and agree to take part."),
    ("agree_needed", "Please tick the box to agree, or choose “I do not agree”."),
    ("disagree", "I do not agree"),
    ("disagree_confirm", "Are you sure you do not want to take part? Nothing more will be recorded."),
    ("disagree_yes", "Yes, I do not want to take part"),
    ("back", "Back"),
    ("questions_title", "About you"),
    ("prefer_not_to_say", "Prefer not to say"),
    ("choose", "Choose…"),
    ("required_note", "Questions marked * need an answer."),
    ("instructions_title", "How to play"),
    ("understand", "I understand"),
    ("controls_title", "Controls check"),
    ("controls_text", "Press each of {keys} (they move you forward, left, back and right), then move the mouse over the box."),
    ("controls_layout", "On your keyboard these are the keys where W, A, S and D are on an English (QWERTY) keyboard."),
    ("controls_box", "move the mouse here"),
    ("mouse", "mouse"),
    ("lobby_title", "Finding you a partner"),
    ("consent_study", "Study"),
    ("consent_lab", "Researchers"),
    ("consent_ethics", "Ethics approval"),
    ("consent_contact", "Contact"),
    (
        "instructions_plan",
        "You will play {trials} trials. Each ends when every cow is in the red zone, or after {seconds} s at most.",
    ),
    ("picture_zone", "the red zone"),
    ("picture_cows", "cows"),
    ("picture_partner", "your partner"),
    ("picture_caption", "What you will see: the field from your own eyes."),
    ("break_title", "Break"),
    ("lobby_wait", "Up to {seconds} s more."),
    ("lobby_notify", "Notify me when my partner is here"),
    ("lobby_notify_on", "You will be notified when your partner is here. Keep this tab open."),
    ("lobby_notify_off", "This browser will not show notifications; this tab's title will change and it will chime."),
    ("paired_title", "Your partner is here!"),
    ("paired_notification", "Your partner is here. Please come back to the study's tab."),
    ("debrief_title", "Thank you"),
    ("comments_label", "Anything you would like to tell us? (optional)"),
    ("finish", "Finish"),
    ("done_title", "All done"),
    ("declined_title", "You are not taking part"),
    ("code_label", "Your code:"),
    ("copy", "Copy"),
    ("copied", "Copied"),
    ("redirecting", "Taking you back in a few seconds…"),
    ("continue_link", "Continue now"),
    ("close_page", "You can close this page now."),
    ("contact", "Questions or problems? Contact {contact}."),
    (
        "contact_none",
        "Questions or problems? Contact the researcher who gave you the link (on Prolific: send them a message there).",
    ),
    ("try_again", "Your answer could not be saved (a problem on our side). Please try again in a moment."),
    ("offline", "The study's server cannot be reached. Check your internet connection and try again."),
    ("stale", "This page was out of date — the study had moved on (perhaps in another tab). Here is where you are now."),
    ("elsewhere_title", "The study is open in another tab"),
    (
        "elsewhere_text",
        "You opened this study in another tab or window of this browser. Please continue there, and close this one.",
    ),
    ("continue_here", "Continue in this tab instead"),
    (
        "seat_elsewhere",
        "This study is open in another tab, window or device. Please continue there. If you closed it, this page takes over within a few seconds.",
    ),
    ("connection_lost", "Connection lost — reconnecting…"),
    ("language", "Language"),
    ("broken_title", "This link does not work"),
    (
        "broken_text",
        "The address you opened is incomplete or not one we know. Please open the link again from where you got it (for example the study page or your e-mail), making sure the whole address is copied.",
    ),
    ("refused_title", "This link cannot be used now"),
    ("full_title", "This session is full"),
    ("full_text", "All places in this session have been taken. Please look for another session, or contact the researchers."),
    ("not_open_title", "This session has not started yet"),
    ("not_open_text", "This session opens in {minutes} minutes. Please come back then, using the same link."),
    ("closed_title", "This session has closed"),
    ("closed_text", "This session is over. Please look for another session, or contact the researchers."),
    ("unknown_study_title", "This study is not available"),
    ("unknown_study_text", "We could not find this study. The link may be incomplete or the study may have ended."),
    ("study_only_title", "Please use your study's link"),
    ("study_only_text", "This server only runs studies. Please open the link the researchers gave you."),
    ("bad_ids_text", "The address carries Prolific details that do not look right. Please open the study again from Prolific."),
    (
        "too_many_text",
        "Too many people started from this network in the last minute. Please wait {seconds} seconds and try again.",
    ),
    ("error_title", "Something went wrong"),
    ("error_text", "The study could not continue because of a problem on our side. Please try again in a minute."),
    ("reload", "Try again"),
    ("hud_trial", "Trial {k} of {n}"),
    ("hud_time", "Time left {time}"),
    ("hud_cows", "Cows in the zone: {k} of {n}"),
    ("hud_alone", "Alone"),
    ("hud_partner_aa", "Partner: artificial herder (blue)"),
    ("hud_partner_human", "Partner: connected (blue)"),
    ("hud_partner_away", "Partner: disconnected"),
    ("notice_title", "Message from the researchers:"),
    ("label_partner", "partner"),
    ("label_partner_aa", "partner"),
    ("label_partner_away", "partner (away)"),
    ("hud_hint", "Click to look around · {keys} to move"),
    ("hud_starting", "Starting in {s}"),
    ("hud_paused_partner", "Paused: your partner lost their connection."),
    ("hud_paused_hidden", "Paused: your partner switched to another tab or window."),
    (
        "hud_partner_replaced",
        "Your partner did not come back. An artificial (computer-controlled) herder takes their place for the rest of the trials.",
    ),
    ("hud_paused", "Paused."),
    ("hud_paused_wait", "Waiting {s} s for them to come back."),
    ("hud_trial_done", "Trial complete."),
    ("hud_time_up", "Time is up."),
    ("hud_next", "Next trial in {s} s."),
    ("hud_break", "Break: the next trial starts in {s} s."),
    ("hud_waiting_partner", "Waiting for your partner to join…"),
    ("hud_all_done", "All trials done — thank you!"),
    ("hud_ended", "The session ended."),
];

/// What the study is, for the default texts.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Design {
    /// Solo blocks only.
    Solo,
    /// Paired blocks with another participant (and what happens without one).
    Human { aa_fallback: bool },
    /// Paired blocks with an artificial herder.
    Artificial,
}

/// A study's participant-facing content, as a study file gives it (every field optional).
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
pub struct ContentFile {
    pub texts: Texts,
    pub strings: BTreeMap<String, Localized>,
    pub questions: Vec<Question>,
    pub default_questions: bool,
    pub codes: Codes,
    pub redirect: Option<String>,
    pub redirects: BTreeMap<String, String>,
    pub contact: Option<String>,
    pub consent_details: ConsentDetails,
    pub languages: Vec<String>,
    pub minutes: Option<u32>,
}

/// What the consent page lists above its text (a study file's `[consent_details]`; every
/// field optional): the study's title as participants know it, the lab running it and its
/// ethics approval. The contact is the study's `contact`.
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ConsentDetails {
    pub title: Option<Localized>,
    pub lab: Option<Localized>,
    pub ethics: Option<Localized>,
}

/// The most a consent detail may say, bytes (a line, not a text).
const MAX_DETAIL_BYTES: usize = 300;

impl ConsentDetails {
    fn validate(&self, languages: &[String]) -> Result<(), String> {
        for (k, v) in [("title", &self.title), ("lab", &self.lab), ("ethics", &self.ethics)] {
            let Some(v) = v else { continue };
            v.check(&format!("consent_details.{k}"), languages)?;
            let texts: Vec<&str> = match v {
                Localized::One(s) => vec![s.as_str()],
                Localized::Many(m) => m.values().map(String::as_str).collect(),
            };
            if texts.iter().any(|s| s.trim().is_empty() || s.len() > MAX_DETAIL_BYTES) {
                return Err(format!("consent_details.{k}: 1 to {MAX_DETAIL_BYTES} bytes (a line)"));
            }
        }
        Ok(())
    }

    /// The facts in `lang`, labelled with the pages' words, contact last.
    pub fn facts(&self, c: &Content, lang: &str) -> Vec<(String, String)> {
        let default = c.languages.first().map(String::as_str).unwrap_or("en");
        let mut out: Vec<(String, String)> =
            [("consent_study", &self.title), ("consent_lab", &self.lab), ("consent_ethics", &self.ethics)]
                .into_iter()
                .filter_map(|(label, v)| v.as_ref().map(|v| (c.string(label, lang), v.get(lang, default).to_string())))
                .collect();
        if let Some(contact) = &c.contact {
            out.push((c.string("consent_contact", lang), contact.clone()));
        }
        out
    }
}

/// A study's participant-facing content with every default filled in.
#[derive(Clone, Debug, Serialize)]
pub struct Content {
    /// The first is the default.
    pub languages: Vec<String>,
    /// Every key of [`TEXT_KEYS`].
    pub texts: BTreeMap<String, Localized>,
    /// Every key of [`STRINGS`].
    pub strings: BTreeMap<String, Localized>,
    /// The questionnaire, in order (empty: no questionnaire page).
    pub questions: Vec<Question>,
    pub codes: Codes,
    /// Per ending (Prolific participants only): where to send them, `{code}` replaced.
    pub redirects: BTreeMap<String, String>,
    pub contact: Option<String>,
    pub consent_details: ConsentDetails,
    pub minutes: u32,
    pub lobby_timeout_s: f64,
}

fn valid_language(l: &str) -> bool {
    (2..=8).contains(&l.len()) && l.chars().all(|c| c.is_ascii_alphanumeric() || c == '-')
}

fn valid_redirect(r: &str) -> bool {
    (r.starts_with("https://") || r.starts_with("http://")) && r.len() <= 2000 && !r.chars().any(char::is_whitespace)
}

impl ContentFile {
    /// Checks the content; errors name the field.
    pub fn validate(&self) -> Result<(), String> {
        let langs = if self.languages.is_empty() { vec!["en".to_string()] } else { self.languages.clone() };
        for l in &langs {
            if !valid_language(l) {
                return Err(format!("languages: `{l}` is not a language tag (en, fr, de-CH, ...)"));
            }
        }
        if langs.len() != langs.iter().collect::<std::collections::BTreeSet<_>>().len() {
            return Err("languages: a language is listed twice".into());
        }
        for key in TEXT_KEYS {
            if let Some(t) = self.texts.get(key) {
                t.check(&format!("texts.{key}"), &langs)?;
            }
        }
        let known: Vec<&str> = STRINGS.iter().map(|(k, _)| *k).collect();
        for (k, v) in &self.strings {
            if !known.contains(&k.as_str()) {
                return Err(format!("strings.{k}: no such string; the strings are {}", known.join(", ")));
            }
            v.check(&format!("strings.{k}"), &langs)?;
        }
        // Another language than English needs every text and question in it (the built-in
        // ones are English only); the pages' words (`[strings]`) it leaves out stay English.
        for l in langs.iter().filter(|l| !l.starts_with("en")) {
            let missing_texts: Vec<&str> = TEXT_KEYS.iter().copied().filter(|k| self.texts.get(k).is_none()).collect();
            if !missing_texts.is_empty() {
                return Err(format!(
                    "language `{l}`: the built-in texts are English only; give texts.{} in {l} too",
                    missing_texts.join(", texts.")
                ));
            }
            if self.default_questions {
                let own: Vec<&str> = self.questions.iter().map(|q| q.id.as_str()).collect();
                let english: Vec<&str> =
                    ["age", "gender", "handedness", "gaming"].into_iter().filter(|d| !own.contains(d)).collect();
                if !english.is_empty() {
                    return Err(format!(
                        "language `{l}`: the default questions are English only; give questions {} in {l} too (or default_questions = false)",
                        english.join(", ")
                    ));
                }
            }
        }
        let mut ids = std::collections::BTreeSet::new();
        for q in &self.questions {
            q.validate(&langs)?;
            if !ids.insert(q.id.as_str()) {
                return Err(format!("question `{}` is given twice", q.id));
            }
        }
        if self.questions.len() > 50 {
            return Err("at most 50 questions".into());
        }
        self.codes.validate()?;
        if let Some(r) = &self.redirect
            && !valid_redirect(r)
        {
            return Err(format!("redirect: `{r}` is not an http(s) address"));
        }
        for (e, r) in &self.redirects {
            if !ENDINGS.contains(&e.as_str()) {
                return Err(format!("redirects.{e}: no such ending; the endings are {}", ENDINGS.join(", ")));
            }
            if !valid_redirect(r) {
                return Err(format!("redirects.{e}: `{r}` is not an http(s) address"));
            }
        }
        if let Some(c) = &self.contact
            && (c.trim().is_empty() || c.len() > 300)
        {
            return Err("contact: 1 to 300 characters (a name and an e-mail address, say)".into());
        }
        self.consent_details.validate(&langs)?;
        if self.minutes.is_some_and(|m| m == 0 || m > 600) {
            return Err("minutes: 1 to 600".into());
        }
        Ok(())
    }

    /// The content with every default filled in for a study of `design`.
    pub fn resolve(&self, design: Design, minutes: u32, lobby_timeout_s: f64) -> Content {
        let languages = if self.languages.is_empty() { vec!["en".to_string()] } else { self.languages.clone() };
        let texts = TEXT_KEYS
            .iter()
            .map(|k| (k.to_string(), self.texts.get(k).cloned().unwrap_or_else(|| Localized::en(&default_text(k, design)))))
            .collect();
        let strings = STRINGS
            .iter()
            .map(|(k, v)| (k.to_string(), self.strings.get(*k).cloned().unwrap_or_else(|| Localized::en(v))))
            .collect();
        let mut questions = if self.default_questions { Question::defaults() } else { vec![] };
        for q in &self.questions {
            match questions.iter_mut().find(|d| d.id == q.id) {
                Some(d) => *d = q.clone(),
                None => questions.push(q.clone()),
            }
        }
        let mut redirects = BTreeMap::new();
        for e in ENDINGS {
            if let Some(r) = self.redirects.get(e).or(self.redirect.as_ref()) {
                redirects.insert(e.to_string(), r.clone());
            }
        }
        Content {
            languages,
            texts,
            strings,
            questions,
            codes: self.codes.clone(),
            redirects,
            contact: self.contact.clone(),
            consent_details: self.consent_details.clone(),
            minutes: self.minutes.unwrap_or(minutes),
            lobby_timeout_s,
        }
    }
}

/// The built-in (English) text of page `key` for a study of `design`: what the thesis'
/// participants were told (ch. 3): the study models how people move and herd; herd the
/// cows into the red zone as quickly as possible; no advice on how to herd; practice
/// trials are not called practice; the partner is a person or an artificial herder,
/// nothing more about it; no hypothesis in the debrief.
pub fn default_text(key: &str, design: Design) -> String {
    let partner = match design {
        Design::Solo => "You will play on your own.",
        Design::Human { aa_fallback: false } => "First you play on your own, then as a team with another participant.",
        Design::Human { aa_fallback: true } => {
            "First you play on your own, then as a team with a partner: another participant or, if nobody is available, an artificial (computer-controlled) herder."
        }
        Design::Artificial => "First you play on your own, then as a team with an artificial (computer-controlled) partner.",
    };
    let partner_line = match design {
        Design::Solo => String::new(),
        Design::Artificial => {
            "- Later an artificial partner herds with you; it appears as a **blue figure**. Work together as a team.\n".into()
        }
        Design::Human { .. } => {
            "- Later a partner herds with you; they appear as a **blue figure**. Work together as a team.\n".into()
        }
    };
    match key {
        "consent" => format!(
            "This study looks at how people move and make decisions in a simple herding game.\n\n\
**What you will do.** In a first-person game, you guide virtual cows into a red zone with the keyboard and mouse. {partner} \
It takes about {{minutes}} minutes.\n\n\
**What we record.** Your movements in the game and your answers to a few questions (such as your age and how often you play video \
games) and, if you came from Prolific, your Prolific ID. We do not ask for your name. The data are used for research only.\n\n\
**Your choice.** Taking part is voluntary. You may stop at any time, without giving a reason, by closing this page.\n\n\
**Feeling unwell.** Some people get motion sickness in first-person games. If you feel unwell, stop and close the page.\n\n\
**Questions.** {{contact}}"
        ),
        "questions" => "Before the game, a few short questions.".into(),
        "instructions" => format!(
            "You see the field through the eyes of your herder. Your task: bring the cows into the **red zone** in the middle of the \
field, as quickly as you can. A trial ends when every cow stands still inside the zone (or when the time is up).\n\n\
- **{{keys}}** move you forward, left, back and right.\n\
- Click the game view, then **move the mouse** to look around (Esc gives you the mouse pointer back).\n\
- At the top you see the time left and how many cows are in the zone.\n\
{partner_line}\n{partner}"
        ),
        "lobby" => {
            "Please wait while we find you a partner, and keep this page open. This can take up to {seconds} seconds.".into()
        }
        "break" => "Take a short break. The next trial starts by itself when the break is over.".into(),
        "debrief" => {
            "Thank you for taking part. This study aims to model how people herd: how they move and which cow they go to next. \
Your data will help to build and test such models.\n\n\
Please do not tell others who may take part what the study is about or how the game works. {contact}"
                .into()
        }
        "declined" => "You chose not to take part. Nothing was recorded apart from this choice.\n\n\
If you came from Prolific, please **return** the study there, so that your place goes to someone else."
            .into(),
        "completed" => "You have finished all the trials.".into(),
        "no_partner" => "We could not find you a partner in time, so the session ends here. This was not your fault.".into(),
        "partner_lost" => {
            "Your partner lost their connection and did not come back, so the session had to end early. This was not your fault."
                .into()
        }
        "disconnected" => "Your connection was lost for too long, so the session had to end early.".into(),
        "interrupted" => "The session ended early because of a problem on our side (the server was stopped or restarted). \
This was not your fault."
            .into(),
        _ => String::new(),
    }
}

impl Content {
    /// The best of the study's languages for an `Accept-Language` header or a `lang` query.
    pub fn pick_language(&self, wanted: Option<&str>) -> String {
        let default = self.languages[0].clone();
        let Some(w) = wanted else { return default };
        let mut tags: Vec<(f32, String)> = w
            .split(',')
            .filter_map(|part| {
                let mut it = part.trim().split(';');
                let tag = it.next()?.trim().to_ascii_lowercase();
                let q = it.find_map(|p| p.trim().strip_prefix("q=").and_then(|q| q.parse::<f32>().ok())).unwrap_or(1.0);
                (!tag.is_empty()).then_some((q, tag))
            })
            .collect();
        tags.sort_by(|a, b| b.0.total_cmp(&a.0));
        for (_, tag) in tags {
            if let Some(l) = self.languages.iter().find(|l| l.to_ascii_lowercase() == tag) {
                return l.clone();
            }
            let primary = tag.split('-').next().unwrap_or("");
            if let Some(l) = self.languages.iter().find(|l| l.to_ascii_lowercase().split('-').next() == Some(primary)) {
                return l.clone();
            }
        }
        default
    }

    /// A language of the study (else its default).
    pub fn language<'a>(&'a self, lang: Option<&'a str>) -> &'a str {
        lang.filter(|l| self.languages.iter().any(|x| x == l)).unwrap_or(&self.languages[0])
    }

    /// Page text `key` in `lang`, Markdown rendered to HTML.
    pub fn html(&self, key: &str, lang: &str) -> String {
        render_markdown(&self.fill(&self.text(key, lang), lang))
    }

    /// Page text `key` in `lang`, as Markdown.
    pub fn text(&self, key: &str, lang: &str) -> String {
        self.texts.get(key).map(|t| t.get(lang, &self.languages[0]).to_string()).unwrap_or_default()
    }

    /// A page word in `lang`.
    pub fn string(&self, key: &str, lang: &str) -> String {
        self.strings.get(key).map(|t| t.get(lang, &self.languages[0]).to_string()).unwrap_or_default()
    }

    /// Every page word in `lang`.
    pub fn strings_in(&self, lang: &str) -> BTreeMap<String, String> {
        self.strings.iter().map(|(k, v)| (k.clone(), v.get(lang, &self.languages[0]).to_string())).collect()
    }

    /// The contact line in `lang`.
    pub fn contact_line(&self, lang: &str) -> String {
        match &self.contact {
            Some(c) => self.string("contact", lang).replace("{contact}", c),
            None => self.string("contact_none", lang),
        }
    }

    /// The placeholders the server knows; `{keys}` & co. are left for the browser.
    fn fill(&self, md: &str, lang: &str) -> String {
        md.replace("{minutes}", &self.minutes.to_string())
            .replace("{seconds}", &format!("{}", self.lobby_timeout_s.ceil() as i64))
            .replace("{contact}", &markdown_literal(&self.contact_line(lang)))
    }

    /// The questionnaire as the browser renders it, in `lang`.
    pub fn questions_view(&self, lang: &str) -> Vec<QuestionView> {
        let d = &self.languages[0];
        self.questions
            .iter()
            .map(|q| QuestionView {
                id: q.id.clone(),
                // A study file's types are checked when it is read (`validate`).
                kind: QuestionKind::parse(&q.kind).unwrap_or(QuestionKind::Text),
                label: q.label.get(lang, d).to_string(),
                help: q.help.as_ref().map(|h| h.get(lang, d).to_string()),
                options: q
                    .options
                    .iter()
                    .map(|o| match o {
                        Choice::Value(v) => ChoiceView { value: v.clone(), label: v.clone() },
                        Choice::Labelled { value, label } => {
                            ChoiceView { value: value.clone(), label: label.get(lang, d).to_string() }
                        }
                    })
                    .collect(),
                min: q.min,
                max: q.max,
                integer: q.integer,
                max_length: q.max_length.unwrap_or(500),
                required: q.required,
                prefer_not_to_say: q.prefer_not_to_say,
            })
            .collect()
    }

    /// Checks a questionnaire's answers (every question, nothing else); returns them to store, in question order.
    pub fn check_answers(&self, answers: &serde_json::Map<String, serde_json::Value>) -> Result<serde_json::Value, String> {
        if let Some(k) = answers.keys().find(|k| !self.questions.iter().any(|q| &q.id == *k)) {
            return Err(format!("unknown question `{k}`"));
        }
        let mut out = serde_json::Map::new();
        for q in &self.questions {
            if let Some(v) = q.answer(answers.get(&q.id))? {
                out.insert(q.id.clone(), v);
            }
        }
        Ok(serde_json::Value::Object(out))
    }
}

/// `s` as Markdown that renders as exactly `s` (an e-mail address with underscores stays one).
fn markdown_literal(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        if matches!(c, '\\' | '`' | '*' | '_' | '[' | ']' | '<' | '>' | '#' | '!' | '|' | '~') {
            out.push('\\');
        }
        out.push(c);
    }
    out
}

/// Markdown to HTML for participants: raw HTML is shown as text, images are dropped
/// (their text kept: nothing is loaded from elsewhere), and links keep only http(s) and
/// mailto addresses (opened in a new tab).
pub fn render_markdown(md: &str) -> String {
    use pulldown_cmark::{Event, Options, Parser, Tag, TagEnd};
    let parser = Parser::new_ext(md, Options::ENABLE_TABLES | Options::ENABLE_STRIKETHROUGH);
    let mut in_image = 0usize;
    let mut dropped_link = Vec::new();
    let events = parser.filter_map(|ev| match ev {
        Event::Html(h) | Event::InlineHtml(h) => Some(Event::Text(h)),
        Event::Start(Tag::Image { .. }) => {
            in_image += 1;
            None
        }
        Event::End(TagEnd::Image) => {
            in_image = in_image.saturating_sub(1);
            None
        }
        Event::Start(Tag::Link { link_type, dest_url, title, id }) => {
            let ok = dest_url.starts_with("https://") || dest_url.starts_with("http://") || dest_url.starts_with("mailto:");
            dropped_link.push(!ok);
            ok.then_some(Event::Start(Tag::Link { link_type, dest_url, title, id }))
        }
        Event::End(TagEnd::Link) => (!dropped_link.pop().unwrap_or(false)).then_some(Event::End(TagEnd::Link)),
        Event::Start(Tag::HtmlBlock) | Event::End(TagEnd::HtmlBlock) => None,
        other => Some(other),
    });
    let events: Vec<Event> = events.collect();
    let mut html = String::new();
    pulldown_cmark::html::push_html(&mut html, events.into_iter());
    html.replace("<a href=", "<a target=\"_blank\" rel=\"noopener noreferrer\" href=")
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

/// A whole page for a browser: a refused link or a broken one (what happened, what to
/// do, whom to contact), never JSON. Every text is escaped.
pub fn refusal_html(title: &str, text: &str, contact: &str, lang: &str) -> String {
    format!(
        "<!doctype html><html lang=\"{}\"><head><meta charset=\"utf-8\"><meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\
<title>{t}</title><style>body{{margin:0;background:#111;font:16px/1.5 system-ui,sans-serif}}main{{max-width:40rem;margin:0 auto;padding:3rem 1.5rem;\
background:#fafaf7;color:#222;min-height:100vh;box-sizing:border-box}}h1{{margin-top:0}}.contact{{color:#555}}</style></head>\
<body><main class=\"page refused\"><h1>{t}</h1><p>{x}</p><p class=\"contact\">{c}</p></main></body></html>",
        esc(lang),
        t = esc(title),
        x = esc(text),
        c = esc(contact),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn markdown_is_rendered_and_sanitised() {
        let h = render_markdown(
            "# Hi\n\n**bold** <script>alert(1)</script> [ok](https://x.org) [bad](javascript:alert(1)) ![img](https://t.example/p.png)\n\n<div onclick=x>raw</div>",
        );
        assert!(h.contains("<h1>Hi</h1>") && h.contains("<strong>bold</strong>"), "{h}");
        assert!(!h.contains("<script") && h.contains("&lt;script&gt;"), "{h}");
        assert!(!h.contains("<div") && h.contains("&lt;div onclick=x&gt;"), "{h}");
        assert!(h.contains("href=\"https://x.org\"") && !h.contains("javascript:") && h.contains("bad"), "{h}");
        assert!(!h.contains("<img") && h.contains("img"), "{h}");
    }

    #[test]
    fn the_contact_is_shown_as_written() {
        let f = ContentFile { contact: Some("Dr A_B, <a_b@lab.example>".into()), ..Default::default() };
        let c = f.resolve(Design::Solo, 10, 60.0);
        let h = c.html("debrief", "en");
        assert!(h.contains("Dr A_B, &lt;a_b@lab.example&gt;"), "{h}");
    }

    #[test]
    fn answers_are_checked_against_the_questions() {
        let c = ContentFile { default_questions: true, ..Default::default() }.resolve(Design::Solo, 10, 60.0);
        let ok = serde_json::json!({ "age": 30, "gender": "female", "handedness": "right", "gaming": "weekly" });
        assert_eq!(c.check_answers(ok.as_object().unwrap()).unwrap(), ok);
        let pnts = serde_json::json!({ "age": "prefer not to say", "gender": "prefer not to say", "handedness": "left", "gaming": "never" });
        assert_eq!(c.check_answers(pnts.as_object().unwrap()).unwrap()["age"], "prefer not to say");
        for bad in [
            serde_json::json!({ "age": 12, "gender": "female", "handedness": "right", "gaming": "weekly" }),
            serde_json::json!({ "age": 30.5, "gender": "female", "handedness": "right", "gaming": "weekly" }),
            serde_json::json!({ "gender": "female", "handedness": "right", "gaming": "weekly" }),
            serde_json::json!({ "age": 30, "gender": "robot", "handedness": "right", "gaming": "weekly" }),
            serde_json::json!({ "age": 30, "gender": "female", "handedness": "right", "gaming": "weekly", "x": 1 }),
        ] {
            assert!(c.check_answers(bad.as_object().unwrap()).is_err(), "{bad}");
        }
    }

    #[test]
    fn languages_are_picked_from_the_browser() {
        let f = ContentFile { languages: vec!["en".into(), "fr".into(), "de-CH".into()], ..Default::default() };
        let c = f.resolve(Design::Solo, 10, 60.0);
        assert_eq!(c.pick_language(Some("fr-FR,fr;q=0.9,en;q=0.8")), "fr");
        assert_eq!(c.pick_language(Some("de;q=0.9,nl")), "de-CH");
        assert_eq!(c.pick_language(Some("es")), "en");
        assert_eq!(c.pick_language(None), "en");
    }

    #[test]
    fn consent_details_are_lines_in_every_language_and_listed_with_the_contact() {
        let one = |s: &str| Some(Localized::One(s.into()));
        let mut f = ContentFile {
            contact: Some("Dr Herd, herd@lab.example".into()),
            consent_details: ConsentDetails { title: one("Herding"), lab: None, ethics: one("HREC 1") },
            ..Default::default()
        };
        assert_eq!(f.validate(), Ok(()));
        let c = f.resolve(Design::Solo, 10, 60.0);
        let facts = f.consent_details.facts(&c, "en");
        assert_eq!(
            facts,
            [
                ("Study".into(), "Herding".into()),
                ("Ethics approval".into(), "HREC 1".into()),
                ("Contact".into(), "Dr Herd, herd@lab.example".into())
            ]
        );
        f.consent_details.lab = one(&"x".repeat(301));
        assert!(f.validate().unwrap_err().contains("consent_details.lab: 1 to 300 bytes"));
        f.consent_details.lab = one("  ");
        assert!(f.validate().unwrap_err().contains("consent_details.lab"));
        // A language the study does not have.
        f.consent_details.lab = Some(Localized::Many([("fr".to_string(), "Labo".to_string())].into_iter().collect()));
        assert!(f.validate().unwrap_err().contains("consent_details.lab: language `fr`"), "{:?}", f.validate());
    }
}
