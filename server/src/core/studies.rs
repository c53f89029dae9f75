//! Study designs: a study file (TOML) names its blocks (solo or paired, practice or test,
//! which condition file and trials, time limit), its between-subjects AA conditions and
//! its completion codes. Each session's assignment — AA condition, player 1/2 swap, and
//! the practice and test orders, shuffled separately from a stored seed — is computed
//! once, in order, balanced, and stored with the participant.

use crate::core::conditions;
use crate::core::content::{Codes, ConsentDetails, Content, ContentFile, Design, Localized, Question, Texts};
use crate::core::trials::parse_trial_list;
use corral_sim::WorldParams;
use rand_core::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

/// A study file.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct StudyFile {
    /// Shown to admins.
    pub name: String,
    /// Seed of every shuffle.
    pub seed: u64,
    /// Who the paired blocks are played with: `human` (pairs from the lobby) or `aa`.
    #[serde(default = "default_partner")]
    pub partner: String,
    /// Between-subjects AA conditions (for `partner = "aa"`, or the lobby's fallback).
    #[serde(default)]
    pub aa_conditions: Vec<AaCondition>,
    /// Lobby wait for a partner, s.
    #[serde(default = "default_lobby")]
    pub lobby_timeout_s: f64,
    /// After the wait: `aa` (the session's AA condition) or `end`.
    #[serde(default = "default_fallback")]
    pub lobby_fallback: String,
    /// Consent text (Markdown; the older spelling of `texts.consent`).
    #[serde(default)]
    pub consent: Option<Localized>,
    /// Codes per ending (`completed`, `declined`, `no_partner`, `partner_lost`,
    /// `disconnected`, `interrupted`); an ending without one shows none.
    #[serde(default)]
    pub completion_codes: Codes,
    /// Where to send Prolific participants at every ending (`{code}` replaced); lab-link
    /// participants see their code instead.
    #[serde(default)]
    pub redirect: Option<String>,
    /// Per ending, instead of `redirect`.
    #[serde(default)]
    pub redirects: std::collections::BTreeMap<String, String>,
    /// Whom participants contact (shown on the consent page, the debrief and every refusal).
    #[serde(default)]
    pub contact: Option<String>,
    /// The consent page's facts: the study's title, the lab, the ethics approval (each
    /// optional; with the contact, listed above the consent text).
    #[serde(default)]
    pub consent_details: ConsentDetails,
    /// The study's languages, the default first (`["en"]`); a participant gets the
    /// browser's best match, or `?lang=` on the link.
    #[serde(default)]
    pub languages: Vec<String>,
    /// How long a session takes, minutes (`{minutes}` in the texts; default: estimated).
    #[serde(default)]
    pub minutes: Option<u32>,
    /// The pages' texts (Markdown; see `content::Texts`): built-in texts that suit the
    /// design where one is left out.
    #[serde(default)]
    pub texts: Texts,
    /// The pages' words (buttons, headings, the HUD) in other languages or other words.
    #[serde(default)]
    pub strings: std::collections::BTreeMap<String, Localized>,
    /// Ask the thesis' demographic questions (age, gender, handedness, video games), each
    /// with "prefer not to say" (default true); `questions` with the same id replace one.
    #[serde(default = "yes")]
    pub default_questions: bool,
    /// More questionnaire items, after the default ones.
    #[serde(default)]
    pub questions: Vec<Question>,
    /// Countdown before each trial, s.
    #[serde(default = "three")]
    pub countdown_s: f64,
    /// Pause between trials, s.
    #[serde(default = "three")]
    pub inter_trial_s: f64,
    /// A longer break after every this many trials of a room (0 = none).
    #[serde(default)]
    pub break_every: u32,
    /// Its length, s.
    #[serde(default = "thirty")]
    pub break_s: f64,
    /// The model's rules for every room of the study: `thesis` (default) or `improved`.
    #[serde(default)]
    pub profile: Option<String>,
    /// Parameter overrides for every room (`"dpmp.k_g" = 40`); they win over the
    /// condition files' own DPMP columns.
    #[serde(default)]
    pub parameters: std::collections::BTreeMap<String, serde_json::Value>,
    /// The thresholds that flag a trial's attention report (`[attention]`; every one has
    /// a default: `core::attention::AttentionLimits`).
    #[serde(default)]
    pub attention: crate::core::attention::AttentionLimits,
    /// Blocks in order: all solo blocks come before the paired ones.
    pub blocks: Vec<Block>,
}

fn default_partner() -> String {
    "human".into()
}
fn default_lobby() -> f64 {
    120.0
}
fn default_fallback() -> String {
    "aa".into()
}

/// An AA condition: a name and a policy (shown to admins as is: a protocol type).
pub use corral_protocol::http::AaCondition;

/// A block of trials.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Block {
    pub name: String,
    /// `practice` or `test`: shuffled separately, never mixed.
    pub kind: String,
    /// `solo` or `paired`.
    pub mode: String,
    /// An embedded condition file; `{player}` becomes 1 or 2 by the session's swap.
    pub conditions: String,
    /// Trial ids, `1-5`.
    pub trials: String,
    /// Time limit, s (default: the file's).
    #[serde(default)]
    pub time_limit_s: Option<f64>,
    /// Shuffle the block's trials per session (default true).
    #[serde(default = "yes")]
    pub shuffle: bool,
    /// A paired block with two participants whose partner does not come back within the
    /// grace window: `end` (default: the session ends, `partner_lost`) or an AA policy
    /// (`sca`, `plan`, `onnx:NAME`) that finishes the block's trials with the one who
    /// stayed (they are told; the trials say `partner_replaced`).
    #[serde(default)]
    pub on_partner_lost: Option<String>,
    /// Pause the room while a participant's tab is hidden, as for an empty seat (the
    /// grace window applies); default false: the thesis did not pause.
    #[serde(default)]
    pub pause_when_hidden: bool,
    /// Mark each cow out of view with an arrow at the edge of the participant's screen;
    /// default false: the thesis showed nothing of what was out of view. Recorded with each
    /// trial (`params.display`).
    #[serde(default)]
    pub cow_markers: bool,
    /// Draw a far cow larger, so that it stays at least 1/30 of the view's height (up to 3x
    /// its size, from about 34 m): readable across the field. Default true; false draws
    /// every cow at its true size, as the thesis did. Recorded with each trial
    /// (`params.display`).
    #[serde(default = "yes")]
    pub readable_cows: bool,
}

fn yes() -> bool {
    true
}

fn three() -> f64 {
    3.0
}

fn thirty() -> f64 {
    30.0
}

/// One session's assignment, stored and shown (to admins as is: a protocol type).
pub use corral_protocol::http::Assignment;

impl StudyFile {
    /// Parses and validates a study file; errors say what is wrong and where.
    pub fn parse(name: &str, text: &str) -> Result<Self, String> {
        let s: StudyFile = toml::from_str(text).map_err(|e| format!("{name}: {e}"))?;
        s.validate().map_err(|e| format!("{name}: {e}"))?;
        Ok(s)
    }

    /// The study's model: its profile and parameter overrides.
    pub fn model(&self) -> Result<corral_sim::ModelParams, String> {
        let mut m = match &self.profile {
            Some(p) => p.parse::<corral_sim::Profile>().map_err(|e| format!("profile: {e}"))?,
            None => corral_sim::Profile::Thesis,
        }
        .params();
        for (k, v) in &self.parameters {
            m.set(k, v.clone()).map_err(|e| format!("parameters: {e}"))?;
        }
        Ok(m)
    }

    /// The participant-facing content as the file gives it.
    pub fn content_file(&self) -> ContentFile {
        let mut texts = self.texts.clone();
        if texts.consent.is_none() {
            texts.consent = self.consent.clone();
        }
        ContentFile {
            texts,
            strings: self.strings.clone(),
            questions: self.questions.clone(),
            default_questions: self.default_questions,
            codes: self.completion_codes.clone(),
            redirect: self.redirect.clone(),
            redirects: self.redirects.clone(),
            contact: self.contact.clone(),
            consent_details: self.consent_details.clone(),
            languages: self.languages.clone(),
            minutes: self.minutes,
        }
    }

    /// What the study's paired blocks are played with, for the default texts.
    pub fn design(&self) -> Design {
        if !self.blocks.iter().any(|b| b.mode == "paired") {
            Design::Solo
        } else if self.partner == "aa" {
            Design::Artificial
        } else {
            Design::Human { aa_fallback: self.lobby_fallback == "aa" }
        }
    }

    /// A rough length of a session, minutes (rounded up to 5): the pages, and per trial
    /// the countdown, the pause after it and about half its time limit (at most 60 s).
    pub fn estimated_minutes(&self) -> u32 {
        let mut s = 300.0;
        for b in &self.blocks {
            let n = parse_trial_list(&b.trials).map(|v| v.len()).unwrap_or(0) as f64;
            s += n * (self.countdown_s + self.inter_trial_s + 0.5 * b.time_limit_s.unwrap_or(60.0).min(60.0));
            if self.break_every > 0 {
                s += (n / f64::from(self.break_every)).floor() * self.break_s;
            }
        }
        ((s / 60.0 / 5.0).ceil() * 5.0) as u32
    }

    /// The participant-facing content with every default filled in.
    pub fn content(&self) -> Content {
        self.content_file().resolve(self.design(), self.estimated_minutes(), self.lobby_timeout_s)
    }

    fn validate(&self) -> Result<(), String> {
        self.model()?;
        self.attention.validate()?;
        if self.consent.is_some() && self.texts.consent.is_some() {
            return Err("give the consent text once: `consent` or `texts.consent`, not both".into());
        }
        self.content_file().validate()?;
        if !(0.0..=60.0).contains(&self.countdown_s) || !(0.0..=600.0).contains(&self.inter_trial_s) {
            return Err("countdown_s must be in [0, 60] and inter_trial_s in [0, 600]".into());
        }
        if self.blocks.is_empty() {
            return Err("a study needs at least one block".into());
        }
        if !matches!(self.partner.as_str(), "human" | "aa") {
            return Err(format!("partner must be `human` or `aa`, not `{}`", self.partner));
        }
        if !matches!(self.lobby_fallback.as_str(), "aa" | "end") {
            return Err(format!("lobby_fallback must be `aa` or `end`, not `{}`", self.lobby_fallback));
        }
        for c in &self.aa_conditions {
            crate::core::policies::Policy::resolve(&c.policy).map_err(|e| format!("AA condition `{}`: {e}", c.name))?;
        }
        let needs_aa = self.partner == "aa" || self.lobby_fallback == "aa";
        let paired = self.blocks.iter().any(|b| b.mode == "paired");
        if paired && needs_aa && self.aa_conditions.is_empty() {
            return Err("paired blocks with an AA partner (or fallback) need at least one aa_conditions entry".into());
        }
        let mut seen_paired = false;
        for b in &self.blocks {
            let at = format!("block `{}`", b.name);
            if !matches!(b.kind.as_str(), "practice" | "test") {
                return Err(format!("{at}: kind must be `practice` or `test`"));
            }
            if let Some(p) = b.on_partner_lost.as_deref().filter(|p| p.trim() != "end") {
                crate::core::policies::Policy::resolve(p).map_err(|e| format!("{at}: on_partner_lost: {e}"))?;
            }
            let herders = match b.mode.as_str() {
                "solo" if seen_paired => return Err(format!("{at}: solo blocks must come before paired ones")),
                "solo" => 1,
                "paired" => {
                    seen_paired = true;
                    2
                }
                other => return Err(format!("{at}: mode must be `solo` or `paired`, not `{other}`")),
            };
            for player in [1, 2] {
                let file = b.conditions.replace("{player}", &player.to_string());
                let set = conditions::embedded(&file, &WorldParams::default())
                    .ok_or_else(|| format!("{at}: no condition file `{file}`"))?;
                for id in parse_trial_list(&b.trials).map_err(|e| format!("{at}: {e}"))? {
                    let t = set.trial(id).ok_or_else(|| format!("{at}: {file} has no trial {id}"))?;
                    if t.herders.len() != herders {
                        return Err(format!(
                            "{at}: trial {id} of {file} has {} herder slots, a {} block needs {herders}",
                            t.herders.len(),
                            b.mode
                        ));
                    }
                }
            }
            if let Some(t) = b.time_limit_s
                && !(t > 0.0 && t <= 3600.0)
            {
                return Err(format!("{at}: time_limit_s must be in (0, 3600]"));
            }
        }
        Ok(())
    }

    /// The assignment of session `k`: AA conditions rotate fastest, the swap flips every
    /// full rotation — so any run of `2 * n_conditions` sessions is fully balanced — and
    /// each block is shuffled with its own stream of the study's seed.
    pub fn assignment(&self, k: u32) -> Assignment {
        let n = self.aa_conditions.len().max(1) as u32;
        let aa_condition = (!self.aa_conditions.is_empty()).then_some((k % n) as usize);
        let swap = (k / n) % 2 == 1;
        let blocks = self
            .blocks
            .iter()
            .enumerate()
            .map(|(bi, b)| {
                let mut ids = parse_trial_list(&b.trials).unwrap_or_default();
                if b.shuffle {
                    let seed = self.seed ^ (u64::from(k) << 20) ^ ((bi as u64) << 52) ^ 0x9e37_79b9_7f4a_7c15;
                    shuffle(&mut ids, seed);
                }
                (b.conditions.replace("{player}", if swap { "2" } else { "1" }), ids)
            })
            .collect();
        Assignment { session: k, aa_condition, swap, blocks }
    }
}

/// Fisher–Yates with a PCG stream: the same seed gives the same order on every machine.
fn shuffle(v: &mut [u32], seed: u64) {
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
    for i in (1..v.len()).rev() {
        let j = (rng.next_u64() % (i as u64 + 1)) as usize;
        v.swap(i, j);
    }
}

/// The study files that ship with Corral (the four designs of the thesis, ch. 3).
pub const SHIPPED: [(&str, &str); 5] = [
    ("demo.toml", include_str!("../../../studies/demo.toml")),
    ("single-target.toml", include_str!("../../../studies/single-target.toml")),
    ("multi-target.toml", include_str!("../../../studies/multi-target.toml")),
    ("human-human.toml", include_str!("../../../studies/human-human.toml")),
    ("human-aa.toml", include_str!("../../../studies/human-aa.toml")),
];

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::content::Design;

    fn human_aa() -> StudyFile {
        StudyFile::parse("human-aa.toml", SHIPPED[4].1).unwrap()
    }

    #[test]
    fn twenty_four_sessions_are_balanced() {
        let s = human_aa();
        let a: Vec<Assignment> = (0..24).map(|k| s.assignment(k)).collect();
        for c in 0..3 {
            assert_eq!(a.iter().filter(|x| x.aa_condition == Some(c)).count(), 8, "condition {c}");
            for swap in [false, true] {
                assert_eq!(
                    a.iter().filter(|x| x.aa_condition == Some(c) && x.swap == swap).count(),
                    4,
                    "condition {c} swap {swap}"
                );
            }
        }
        assert_eq!(a.iter().filter(|x| x.swap).count(), 12);
        // The swap picks the player file.
        for x in &a {
            let want = if x.swap { "iniExperimentC-HumanAA-HumanPlayer2" } else { "iniExperimentC-HumanAA-HumanPlayer1" };
            assert_eq!(x.blocks[2].0, want);
        }
    }

    #[test]
    fn practice_and_test_are_shuffled_separately_and_never_mix() {
        let s = human_aa();
        for k in 0..24 {
            let a = s.assignment(k);
            let sorted = |v: &Vec<u32>| {
                let mut v = v.clone();
                v.sort();
                v
            };
            assert_eq!(sorted(&a.blocks[0].1), (1..=5).collect::<Vec<_>>());
            assert_eq!(sorted(&a.blocks[1].1), (1..=6).collect::<Vec<_>>(), "paired practice is trials 1-6 only");
            assert_eq!(sorted(&a.blocks[2].1), (7..=24).collect::<Vec<_>>(), "test is trials 7-24 only");
        }
        // Orders differ across sessions (they are shuffled), but not across runs.
        let orders: std::collections::HashSet<Vec<u32>> = (0..24).map(|k| s.assignment(k).blocks[2].1.clone()).collect();
        assert!(orders.len() > 20);
    }

    #[test]
    fn the_same_seed_gives_the_same_order() {
        let s = human_aa();
        assert_eq!(s.assignment(5), human_aa().assignment(5));
        let mut other = human_aa();
        other.seed += 1;
        assert_ne!(s.assignment(5).blocks[2].1, other.assignment(5).blocks[2].1);
        // A stored expectation: changing the shuffle would change every study's orders.
        assert_eq!(s.assignment(0).blocks[0].1.len(), 5);
        let again: Vec<Vec<u32>> = (0..3).map(|k| human_aa().assignment(k).blocks[2].1.clone()).collect();
        let first: Vec<Vec<u32>> = (0..3).map(|k| s.assignment(k).blocks[2].1.clone()).collect();
        assert_eq!(again, first);
    }

    #[test]
    fn broken_study_files_say_what_is_wrong() {
        let base = SHIPPED[4].1;
        let e = StudyFile::parse("x.toml", &base.replace("iniExperimentA\"", "iniExperimentZ\"")).unwrap_err();
        assert!(e.contains("no condition file `iniExperimentZ`"), "{e}");
        let e = StudyFile::parse("x.toml", &base.replace("policy = \"sca\"", "policy = \"smart\"")).unwrap_err();
        assert!(e.contains("AA condition `heuristic-sca`: unknown policy `smart`"), "{e}");
        let e = StudyFile::parse("x.toml", &base.replace("onnx:sp-drl", "onnx:models/none.onnx")).unwrap_err();
        assert!(e.contains("AA condition `sp-drl`: model models/none.onnx: No such file"), "{e}");
        let e = StudyFile::parse("x.toml", &base.replace("trials = \"7-24\"", "trials = \"7-30\"")).unwrap_err();
        assert!(e.contains("has no trial 25"), "{e}");
        let e = StudyFile::parse("x.toml", &base.replace("mode = \"solo\"", "mode = \"paired\"")).unwrap_err();
        assert!(e.contains("has 1 herder slots, a paired block needs 2"), "{e}");
        let e = StudyFile::parse("x.toml", "name = 1").unwrap_err();
        assert!(e.starts_with("x.toml:"), "{e}");
        let lost = |p: &str| base.replace("trials = \"7-24\"", &format!("trials = \"7-24\"\non_partner_lost = \"{p}\""));
        let e = StudyFile::parse("x.toml", &lost("smart")).unwrap_err();
        assert!(e.contains("on_partner_lost: unknown policy `smart`"), "{e}");
        for ok in ["end", "sca", "onnx:hs-drl"] {
            let s = StudyFile::parse("x.toml", &lost(ok)).unwrap();
            assert!(s.blocks.iter().any(|b| b.on_partner_lost.as_deref() == Some(ok)), "{ok}");
        }
    }

    #[test]
    fn attention_thresholds_and_pause_when_hidden_are_read_and_checked() {
        let base = SHIPPED[4].1;
        let s = StudyFile::parse("x.toml", base).unwrap();
        assert_eq!(s.attention, crate::core::attention::AttentionLimits::default());
        assert!(s.blocks.iter().all(|b| !b.pause_when_hidden), "off by default: the thesis did not pause");
        let text = base.replace("trials = \"7-24\"", "trials = \"7-24\"\npause_when_hidden = true")
            + "\n[attention]\nmax_idle_s = 8\nmin_fps_p5 = 30\n";
        let s = StudyFile::parse("x.toml", &text).unwrap();
        assert_eq!((s.attention.max_idle_s, s.attention.min_fps_p5, s.attention.max_hidden_s), (8.0, 30.0, 1.0));
        assert!(s.blocks.iter().any(|b| b.pause_when_hidden), "the block that pauses");
        let e = StudyFile::parse("x.toml", &(base.to_string() + "\n[attention]\nmax_idle_s = -3\n")).unwrap_err();
        assert!(e.contains("attention.max_idle_s"), "{e}");
        let e = StudyFile::parse("x.toml", &(base.to_string() + "\n[attention]\nmax_tabs = 3\n")).unwrap_err();
        assert!(e.contains("max_tabs"), "{e}");
    }

    /// The shipped designs' texts, reviewed against the thesis' procedure (ch. 3, 7, 8):
    /// the partner is named as it is (another participant, or an artificial herder and
    /// nothing more about it), nobody is told which trials are practice, no advice on how
    /// to herd, no hypothesis in the debrief; the keys are the participant's own.
    #[test]
    fn shipped_texts_suit_their_design() {
        use crate::core::content::TEXT_KEYS;
        for (name, text) in SHIPPED {
            let s = StudyFile::parse(name, text).unwrap();
            let c = s.content();
            let (consent, instructions, debrief) =
                (c.text("consent", "en"), c.text("instructions", "en"), c.text("debrief", "en"));
            for t in [&consent, &instructions, &debrief] {
                let l = t.to_lowercase();
                for word in
                    ["hypothes", "expect", "predict", "human-like", "practice", "push", "behind the cow", "heuristic", "drl"]
                {
                    assert!(!l.contains(word), "{name}: `{word}` in {t}");
                }
            }
            assert!(instructions.contains("{keys}") && !instructions.contains("W A S D"), "{name}: keys by layout");
            match s.design() {
                Design::Solo => assert!(!consent.contains("partner") && !instructions.contains("partner"), "{name}"),
                Design::Human { aa_fallback: false } => {
                    assert!(consent.contains("another participant") && !consent.contains("artificial"), "{name}")
                }
                Design::Human { aa_fallback: true } => {
                    assert!(consent.contains("another participant") && consent.contains("artificial"), "{name}")
                }
                Design::Artificial => assert!(
                    consent.contains("artificial partner")
                        && !consent.contains("another participant")
                        && debrief.contains("computer-controlled"),
                    "{name}"
                ),
            }
            assert!(
                consent.contains("{minutes}") && c.html("consent", "en").contains(&format!("about {} minutes", c.minutes)),
                "{name}"
            );
            for k in TEXT_KEYS {
                assert!(!c.html(k, "en").trim().is_empty(), "{name}: page {k} is empty");
            }
            assert_eq!(c.questions.iter().map(|q| q.id.as_str()).collect::<Vec<_>>(), ["age", "gender", "handedness", "gaming"]);
            assert!(c.questions.iter().all(|q| q.prefer_not_to_say), "{name}: every default question has prefer not to say");
        }
    }

    #[test]
    fn bad_content_says_what_is_wrong() {
        let base = SHIPPED[1].1; // single-target
        let with = |extra: &str| StudyFile::parse("x.toml", &format!("{extra}\n{base}")).unwrap_err();
        let e = with("consent = \"a\"");
        assert!(e.contains("give the consent text once"), "{e}");
        let e = StudyFile::parse("x.toml", &base.replace("[texts]", "[texts]\nwelcome = \"hi\"")).unwrap_err();
        assert!(e.contains("unknown field `welcome`"), "{e}");
        let e = with("languages = [\"en\", \"fr\"]");
        assert!(e.contains("texts.consent: the study has languages en, fr"), "{e}");
        let e = with("redirect = \"javascript:alert(1)\"");
        assert!(e.contains("redirect: `javascript:alert(1)` is not an http(s) address"), "{e}");
        let e = with("redirects = { finished = \"https://x.org\" }");
        assert!(e.contains("redirects.finished: no such ending"), "{e}");
        let e = StudyFile::parse("x.toml", &base.replace("[texts]", "[strings]\ncontinu = \"Go\"\n\n[texts]")).unwrap_err();
        assert!(e.contains("strings.continu: no such string"), "{e}");
        let q = |body: &str| StudyFile::parse("x.toml", &format!("{base}\n[[questions]]\n{body}")).unwrap_err();
        let e = q("id = \"mood\"\ntype = \"choice\"\nlabel = \"Mood\"\noptions = [\"good\"]");
        assert!(e.contains("question `mood`: a choice question needs at least two options"), "{e}");
        let e = q("id = \"Mood!\"\ntype = \"text\"\nlabel = \"Mood\"");
        assert!(e.contains("an id is 1 to 32 of a-z"), "{e}");
        let e = q("id = \"mood\"\ntype = \"slider\"\nlabel = \"Mood\"");
        assert!(e.contains("type must be `number`, `choice` or `text`, not `slider`"), "{e}");
        let e = q("id = \"n\"\ntype = \"number\"\nlabel = \"N\"\nmin = 5\nmax = 1");
        assert!(e.contains("min 5 is above max 1"), "{e}");
        let e = with("redirect = 5");
        assert!(e.contains("invalid type: integer `5`, expected a string"), "{e}");
        let e = StudyFile::parse("x.toml", &base.replace("[texts]", "[texts]\nlobby = 5")).unwrap_err();
        assert!(e.contains("a text is a string, or a table of strings by language"), "{e}");
        let e = StudyFile::parse("x.toml", &base.replace("CORRAL-A-DONE", "DONE CODE")).unwrap_err();
        assert!(e.contains("completion_codes.completed: a code is 1 to 64"), "{e}");
    }

    #[test]
    fn a_study_in_two_languages() {
        let base = SHIPPED[1].1;
        let mut fr = base.to_string();
        // Every text and question in both languages; the pages' words fall back to English.
        let texts = crate::core::content::TEXT_KEYS
            .iter()
            .map(|k| format!("{k} = {{ en = \"E {k}\", fr = \"F {k}\" }}"))
            .collect::<Vec<_>>()
            .join("\n");
        let start = fr.find("[texts]").unwrap();
        let end = fr.find("# Time limits").unwrap();
        fr.replace_range(
            start..end,
            &format!("[texts]\n{texts}\n\n[strings]\ncontinue = {{ en = \"Continue\", fr = \"Continuer\" }}\n\n"),
        );
        let fr = format!(
            "languages = [\"en\", \"fr\"]\ndefault_questions = false\n{fr}\n[[questions]]\nid = \"age\"\ntype = \"number\"\nlabel = {{ en = \"Age\", fr = \"Âge\" }}\nprefer_not_to_say = true\n"
        );
        let s = StudyFile::parse("x.toml", &fr).unwrap_or_else(|e| panic!("{e}"));
        let c = s.content();
        assert_eq!(c.html("consent", "fr"), "<p>F consent</p>\n");
        assert_eq!(c.string("continue", "fr"), "Continuer");
        assert_eq!(c.string("finish", "fr"), "Finish", "a word it leaves out stays English");
        assert_eq!(c.questions_view("fr")[0].label, "Âge");
        assert_eq!(c.pick_language(Some("fr-CA,fr;q=0.9")), "fr");
        // Without the default questions' translation, it says so.
        let e = StudyFile::parse("x.toml", &fr.replace("default_questions = false\n", "")).unwrap_err();
        assert!(e.contains("the default questions are English only; give questions gender, handedness, gaming in fr"), "{e}");
    }

    #[test]
    fn shipped_designs_are_valid() {
        for (name, text) in SHIPPED {
            StudyFile::parse(name, text).unwrap_or_else(|e| panic!("{e}"));
        }
    }

    /// The shipped time limits fit the task: SCA herders in every slot, under the
    /// study's own profile and parameters, finish every trial of every block (both
    /// player files) within the block's limit, with room to spare for people (the AA's
    /// slowest trial takes at most 75 % of the limit).
    #[test]
    fn shipped_time_limits_fit_the_task() {
        use corral_sim::headless::{artificial_world, run_trial};
        use corral_sim::{Heuristic, Outcome, PolicyKind, TargetSelector};
        for (name, text) in SHIPPED {
            let study = StudyFile::parse(name, text).unwrap();
            let model = study.model().unwrap();
            for b in &study.blocks {
                let limit = b.time_limit_s.unwrap_or_else(|| panic!("{name} block {}: no time_limit_s", b.name));
                for player in ["1", "2"] {
                    let file = b.conditions.replace("{player}", player);
                    let set = crate::core::conditions::embedded(&file, &model.world).unwrap();
                    for id in crate::core::trials::parse_trial_list(&b.trials).unwrap() {
                        let cond = set.trial(id).unwrap();
                        let sel: Vec<Box<dyn TargetSelector>> = (0..cond.herders.len())
                            .map(|_| Box::new(Heuristic::new(PolicyKind::Sca, &model.selection)) as Box<dyn TargetSelector>)
                            .collect();
                        let s = run_trial(id, artificial_world(cond, sel, &model, limit, 0), |_| {});
                        assert_eq!(
                            s.outcome,
                            Outcome::Contained,
                            "{name} block {} ({file}) trial {id}: SCA timed out at {limit} s",
                            b.name
                        );
                        assert!(
                            s.duration_s <= 0.75 * limit,
                            "{name} block {} ({file}) trial {id}: SCA needed {:.1} s of {limit} s",
                            b.name,
                            s.duration_s
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn a_study_names_its_profile_and_parameters() {
        let base = SHIPPED[4].1;
        let with =
            base.replace("partner = \"aa\"", "partner = \"aa\"\nprofile = \"improved\"\nparameters = { \"dpmp.k_g\" = 40.0 }");
        let s = StudyFile::parse("x.toml", &with).unwrap();
        let m = s.model().unwrap();
        assert_eq!(m.profile, corral_sim::Profile::Improved);
        assert!(m.selection.release_settling);
        assert_eq!(m.dpmp.k_g, 40.0);
        // The override also wins over a condition file's own DPMP columns.
        let set = crate::core::conditions::embedded("iniExperimentC-HumanAA-HumanPlayer1", &m.world).unwrap();
        assert_eq!(m.dpmp_for(set.trials[0].dpmp.as_ref()).k_g, 40.0);
        assert_eq!(StudyFile::parse("x.toml", base).unwrap().model().unwrap().profile, corral_sim::Profile::Thesis);
        let e =
            StudyFile::parse("x.toml", &base.replace("partner = \"aa\"", "partner = \"aa\"\nprofile = \"fast\"")).unwrap_err();
        assert!(e.contains("unknown profile `fast`"), "{e}");
        let e =
            StudyFile::parse("x.toml", &base.replace("partner = \"aa\"", "partner = \"aa\"\nparameters = { \"dpmp.kg\" = 1 }"))
                .unwrap_err();
        assert!(e.contains("unknown parameter `kg` in `dpmp`"), "{e}");
    }
}
