//! Whether a participant was paying attention: what their page reports after each trial
//! ([`AttentionReport`], protocol 2.1), how it is checked before it is stored, and the
//! study's thresholds that flag a trial (`[attention]` in a study file; docs/studies.md).

use corral_protocol::AttentionReport;
use serde::{Deserialize, Serialize};

/// A study's thresholds: a trial whose report goes over one is flagged with its name
/// (`hidden`, `blur`, `idle`, `pointer_lock`, `fps`) in the export's `attention` table and
/// on the admin's participants screen. Nothing is paused or refused by them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AttentionLimits {
    /// `hidden`: the tab was hidden for longer than this, s.
    pub max_hidden_s: f64,
    /// `blur`: the window was out of focus for longer than this, s.
    pub max_blur_s: f64,
    /// `idle`: no key or mouse input for longer than this at a stretch, s.
    pub max_idle_s: f64,
    /// `pointer_lock`: mouse look was lost more often than this.
    pub max_pointer_lock_lost: u32,
    /// `fps`: the slowest 5 % of frames ran under this frame rate, frames/s.
    pub min_fps_p5: f64,
}

impl Default for AttentionLimits {
    fn default() -> Self {
        AttentionLimits { max_hidden_s: 1.0, max_blur_s: 5.0, max_idle_s: 20.0, max_pointer_lock_lost: 2, min_fps_p5: 20.0 }
    }
}

impl AttentionLimits {
    /// Every threshold finite and not negative.
    pub fn validate(&self) -> Result<(), String> {
        for (name, v) in [
            ("max_hidden_s", self.max_hidden_s),
            ("max_blur_s", self.max_blur_s),
            ("max_idle_s", self.max_idle_s),
            ("min_fps_p5", self.min_fps_p5),
        ] {
            if !(v.is_finite() && (0.0..=86_400.0).contains(&v)) {
                return Err(format!("attention.{name} must be a number in [0, 86400], not {v}"));
            }
        }
        Ok(())
    }

    /// The thresholds `r` goes over, by name (empty: nothing to flag).
    pub fn flags(&self, r: &AttentionReport) -> Vec<&'static str> {
        let mut f = Vec::new();
        if r.hidden_s > self.max_hidden_s {
            f.push("hidden");
        }
        if r.blur_s > self.max_blur_s {
            f.push("blur");
        }
        if r.longest_idle_s > self.max_idle_s {
            f.push("idle");
        }
        if r.pointer_lock_lost > self.max_pointer_lock_lost {
            f.push("pointer_lock");
        }
        if r.frames > 0 && r.fps_p5 < self.min_fps_p5 {
            f.push("fps");
        }
        f
    }
}

/// Longest time a report may cover, s: a day (a trial with every pause at most lasts
/// minutes; this only keeps nonsense out of the log).
const MAX_OBSERVED_S: f64 = 86_400.0;
/// Most events of one kind a report may count.
const MAX_COUNT: u32 = 1_000_000;

/// Checks a report from the internet before it is stored: every number finite and in
/// range, times within what was observed, the layout a short name. The error says which.
pub fn check(r: &AttentionReport) -> Result<(), String> {
    let within = |name: &str, v: f64, hi: f64| {
        if v.is_finite() && (0.0..=hi).contains(&v) {
            Ok(())
        } else {
            Err(format!("{name} must be a number in [0, {hi}], not {v}"))
        }
    };
    within("observed_s", r.observed_s, MAX_OBSERVED_S)?;
    // Times measured inside the observed span (a little slack for rounding of clocks).
    let span = r.observed_s + 1.0;
    within("hidden_s", r.hidden_s, span)?;
    within("blur_s", r.blur_s, span)?;
    within("longest_idle_s", r.longest_idle_s, span)?;
    within("longest_frame_ms", r.longest_frame_ms, span * 1e3)?;
    within("fps_median", r.fps_median, 1000.0)?;
    within("fps_p5", r.fps_p5, 1000.0)?;
    for (name, n) in [
        ("hidden_count", r.hidden_count),
        ("blur_count", r.blur_count),
        ("pointer_lock_lost", r.pointer_lock_lost),
        ("frames", r.frames),
    ] {
        if n > MAX_COUNT {
            return Err(format!("{name} must be at most {MAX_COUNT}, not {n}"));
        }
    }
    let layout = &r.keyboard_layout;
    if layout.is_empty() || layout.len() > 32 || !layout.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_') {
        return Err("keyboard_layout must be 1 to 32 letters, digits, `-` or `_`".into());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report() -> AttentionReport {
        AttentionReport {
            observed_s: 40.0,
            hidden_s: 0.0,
            hidden_count: 0,
            blur_s: 0.0,
            blur_count: 0,
            pointer_lock_lost: 0,
            longest_idle_s: 2.0,
            frames: 2400,
            fps_median: 60.0,
            fps_p5: 55.0,
            longest_frame_ms: 40.0,
            keyboard_layout: "qwerty".into(),
        }
    }

    #[test]
    fn an_attentive_trial_has_no_flags_and_each_threshold_its_own() {
        let l = AttentionLimits::default();
        assert!(l.flags(&report()).is_empty());
        let r = AttentionReport { hidden_s: 5.0, hidden_count: 1, blur_s: 6.0, blur_count: 1, ..report() };
        assert_eq!(l.flags(&r), ["hidden", "blur"]);
        let r = AttentionReport { longest_idle_s: 25.0, pointer_lock_lost: 3, fps_p5: 12.0, ..report() };
        assert_eq!(l.flags(&r), ["idle", "pointer_lock", "fps"]);
        // No frames drawn (the tab hidden the whole trial): no frame-rate flag from zeros.
        let r = AttentionReport { frames: 0, fps_median: 0.0, fps_p5: 0.0, hidden_s: 40.0, ..report() };
        assert_eq!(l.flags(&r), ["hidden"]);
        let strict = AttentionLimits { max_idle_s: 1.0, ..l };
        assert_eq!(strict.flags(&report()), ["idle"]);
    }

    #[test]
    fn reports_out_of_range_are_refused_with_the_field_named() {
        assert!(check(&report()).is_ok());
        for (r, field) in [
            (AttentionReport { observed_s: f64::NAN, ..report() }, "observed_s"),
            (AttentionReport { hidden_s: 50.0, ..report() }, "hidden_s"),
            (AttentionReport { blur_s: -1.0, ..report() }, "blur_s"),
            (AttentionReport { fps_p5: f64::INFINITY, ..report() }, "fps_p5"),
            (AttentionReport { frames: u32::MAX, ..report() }, "frames"),
            (AttentionReport { keyboard_layout: "<script>".into(), ..report() }, "keyboard_layout"),
            (AttentionReport { keyboard_layout: String::new(), ..report() }, "keyboard_layout"),
        ] {
            let e = check(&r).unwrap_err();
            assert!(e.contains(field), "{e}");
        }
    }

    #[test]
    fn limits_are_checked() {
        assert!(AttentionLimits::default().validate().is_ok());
        let e = AttentionLimits { max_idle_s: -1.0, ..Default::default() }.validate().unwrap_err();
        assert!(e.contains("max_idle_s"), "{e}");
    }
}
