//! The original condition files, embedded in the binary so the server runs anywhere.

use corral_sim::{ConditionSet, WorldParams, parse_conditions};

/// `(name, text)` of every shipped condition file.
pub const EMBEDDED: [(&str, &str); 5] = [
    ("iniExperimentA.csv", include_str!("../../reference-data/conditions/iniExperimentA.csv")),
    ("iniExperimentB.csv", include_str!("../../reference-data/conditions/iniExperimentB.csv")),
    ("iniExperimentC.csv", include_str!("../../reference-data/conditions/iniExperimentC.csv")),
    (
        "iniExperimentC-HumanAA-HumanPlayer1.csv",
        include_str!("../../reference-data/conditions/iniExperimentC-HumanAA-HumanPlayer1.csv"),
    ),
    (
        "iniExperimentC-HumanAA-HumanPlayer2.csv",
        include_str!("../../reference-data/conditions/iniExperimentC-HumanAA-HumanPlayer2.csv"),
    ),
];

/// An embedded condition file by name (with or without `.csv`).
pub fn embedded(name: &str, params: &WorldParams) -> Option<ConditionSet> {
    let want = name.trim_end_matches(".csv");
    EMBEDDED
        .iter()
        .find(|(n, _)| n.trim_end_matches(".csv") == want)
        .map(|(n, text)| parse_conditions(n, text, params).expect("embedded condition files are valid"))
}

#[cfg(test)]
mod tests {
    #[test]
    fn all_embedded_files_parse() {
        for (name, _) in super::EMBEDDED {
            assert!(super::embedded(name, &Default::default()).is_some());
        }
        assert!(super::embedded("iniExperimentA", &Default::default()).is_some());
        assert!(super::embedded("nope", &Default::default()).is_none());
    }
}
