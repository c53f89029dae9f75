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

/// The iniExperimentA trials that have a mean human trajectory (ch. 4's training set).
pub const MEAN_TRAJECTORY_TRIALS: [u32; 12] = [6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17];

/// The mean human trajectory of iniExperimentA trial `id` (`reference-data/mean-human-trajectories/`).
pub fn mean_trajectory(id: u32) -> Option<&'static str> {
    Some(match id {
        6 => include_str!("../../reference-data/mean-human-trajectories/MEAN_HUMAN_Trial_ID_06.csv"),
        7 => include_str!("../../reference-data/mean-human-trajectories/MEAN_HUMAN_Trial_ID_07.csv"),
        8 => include_str!("../../reference-data/mean-human-trajectories/MEAN_HUMAN_Trial_ID_08.csv"),
        9 => include_str!("../../reference-data/mean-human-trajectories/MEAN_HUMAN_Trial_ID_09.csv"),
        10 => include_str!("../../reference-data/mean-human-trajectories/MEAN_HUMAN_Trial_ID_10.csv"),
        11 => include_str!("../../reference-data/mean-human-trajectories/MEAN_HUMAN_Trial_ID_11.csv"),
        12 => include_str!("../../reference-data/mean-human-trajectories/MEAN_HUMAN_Trial_ID_12.csv"),
        13 => include_str!("../../reference-data/mean-human-trajectories/MEAN_HUMAN_Trial_ID_13.csv"),
        14 => include_str!("../../reference-data/mean-human-trajectories/MEAN_HUMAN_Trial_ID_14.csv"),
        15 => include_str!("../../reference-data/mean-human-trajectories/MEAN_HUMAN_Trial_ID_15.csv"),
        16 => include_str!("../../reference-data/mean-human-trajectories/MEAN_HUMAN_Trial_ID_16.csv"),
        17 => include_str!("../../reference-data/mean-human-trajectories/MEAN_HUMAN_Trial_ID_17.csv"),
        _ => return None,
    })
}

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
        for id in super::MEAN_TRAJECTORY_TRIALS {
            let text = super::mean_trajectory(id).unwrap();
            assert_eq!(corral_sim::conditions::parse_mean_trajectory("m", text).unwrap().len(), 1000);
        }
        assert!(super::mean_trajectory(5).is_none());
    }
}
