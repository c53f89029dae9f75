//! Trial selections on the command line: `1,4-6` = trials 1, 4, 5 and 6.

/// Trial ids a list may name (`corral simulate`, study files).
pub const MAX_LISTED_TRIALS: usize = 100_000;

/// Parses a comma-separated list of ids and inclusive ranges (at most
/// [`MAX_LISTED_TRIALS`] ids).
pub fn parse_trial_list(s: &str) -> Result<Vec<u32>, String> {
    parse_trial_list_max(s, MAX_LISTED_TRIALS)
}

/// Parses a trial list naming at most `max` trials. The length is checked before
/// anything is expanded: `0-4294967295` is refused without allocating.
pub fn parse_trial_list_max(s: &str, max: usize) -> Result<Vec<u32>, String> {
    if s.len() > crate::core::limits::MAX_TRIAL_LIST_CHARS {
        return Err(format!(
            "the trial list has {} characters; the limit is {}",
            s.len(),
            crate::core::limits::MAX_TRIAL_LIST_CHARS
        ));
    }
    let mut out = Vec::new();
    let too_many = |n: u64| format!("the trial list names {n} trials or more; the limit is {max}");
    for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let num = |x: &str| x.trim().parse::<u32>().map_err(|_| format!("`{x}` in --trials is not a trial id"));
        match part.split_once('-') {
            Some((a, b)) => {
                let (a, b) = (num(a)?, num(b)?);
                if a > b {
                    return Err(format!("range `{part}` in --trials runs backwards"));
                }
                let n = u64::from(b - a) + 1 + out.len() as u64;
                if n > max as u64 {
                    return Err(too_many(n));
                }
                out.extend(a..=b);
            }
            None => {
                if out.len() >= max {
                    return Err(too_many(out.len() as u64 + 1));
                }
                out.push(num(part)?)
            }
        }
    }
    if out.is_empty() {
        return Err("--trials is empty".into());
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lists_and_ranges() {
        assert_eq!(parse_trial_list("1,4-6").unwrap(), vec![1, 4, 5, 6]);
        assert_eq!(parse_trial_list(" 3 ").unwrap(), vec![3]);
        assert!(parse_trial_list("6-4").unwrap_err().contains("backwards"));
        assert!(parse_trial_list("a").unwrap_err().contains("`a`"));
        assert!(parse_trial_list("").is_err());
    }

    #[test]
    fn huge_lists_are_refused_before_they_are_expanded() {
        let e = parse_trial_list_max("0-4294967295", 1000).unwrap_err();
        assert!(e.contains("names 4294967296 trials or more; the limit is 1000"), "{e}");
        assert!(parse_trial_list("0-4294967295").unwrap_err().contains("the limit is 100000"));
        assert_eq!(parse_trial_list_max("1-1000", 1000).unwrap().len(), 1000);
        assert!(parse_trial_list_max("1-1000,5", 1000).unwrap_err().contains("1001"));
        let long = "1,".repeat(3000);
        assert!(parse_trial_list(&long).unwrap_err().contains("characters; the limit is 4096"));
    }
}
