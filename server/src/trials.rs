//! Trial selections on the command line: `1,4-6` = trials 1, 4, 5 and 6.

/// Parses a comma-separated list of ids and inclusive ranges.
pub fn parse_trial_list(s: &str) -> Result<Vec<u32>, String> {
    let mut out = Vec::new();
    for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let num = |x: &str| x.trim().parse::<u32>().map_err(|_| format!("`{x}` in --trials is not a trial id"));
        match part.split_once('-') {
            Some((a, b)) => {
                let (a, b) = (num(a)?, num(b)?);
                if a > b {
                    return Err(format!("range `{part}` in --trials runs backwards"));
                }
                out.extend(a..=b);
            }
            None => out.push(num(part)?),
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
}
