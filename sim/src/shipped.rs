//! The data the thesis' studies published, shipped with every binary (compiled in, so
//! nothing reads a file): the original condition files and the mean human trajectories
//! (`reference-data/`). The server, the Python bindings, the benchmarks and the tests all
//! take them from here.

use crate::conditions::{ConditionSet, parse_conditions};
use crate::params::WorldParams;

/// `(name, text)` of every shipped condition file.
pub const CONDITION_FILES: [(&str, &str); 5] = [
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

/// The text of a shipped condition file by name (with or without `.csv`).
pub fn condition_text(name: &str) -> Option<(&'static str, &'static str)> {
    let want = name.trim_end_matches(".csv");
    CONDITION_FILES.iter().copied().find(|(n, _)| n.trim_end_matches(".csv") == want)
}

/// A shipped condition file, parsed (with or without `.csv`).
pub fn conditions(name: &str, params: &WorldParams) -> Option<ConditionSet> {
    condition_text(name).map(|(n, text)| parse_conditions(n, text, params).expect("the shipped condition files are valid"))
}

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

#[cfg(test)]
mod tests {
    #[test]
    fn every_shipped_file_parses() {
        for (name, _) in super::CONDITION_FILES {
            assert!(super::conditions(name, &Default::default()).is_some());
        }
        assert!(super::conditions("iniExperimentA", &Default::default()).is_some());
        assert!(super::conditions("nope", &Default::default()).is_none());
        for id in super::MEAN_TRAJECTORY_TRIALS {
            let text = super::mean_trajectory(id).unwrap();
            assert_eq!(crate::conditions::parse_mean_trajectory("m", text).unwrap().len(), 1000);
        }
        assert!(super::mean_trajectory(5).is_none());
    }
}
