//! What the discovery commands print and parse (`replicate recordings`, `discover`), kept out of
//! `main.rs` so that tests can call it; it sits above [`crate::discrepancy`] because it reads
//! its types.

use std::path::Path;

use crate::discrepancy::Recordings;
use crate::discrepancy::catalog::{CatalogError, Mechanism};

/// The text `replicate recordings FILE` prints: a line saying the file is valid, then a Markdown
/// table of its observations.
pub fn recordings_table(file: &Path, r: &Recordings) -> String {
    let mut t = format!(
        "{}: {} observations, valid\n| id | observable | conditions | value | unit |\n|---|---|---|---|---|",
        file.display(),
        r.observations.len()
    );
    for o in &r.observations {
        let value = match (&o.value, &o.uncertainty, &o.curve) {
            (Some(v), Some(u), _) => format!("{v} ± {u}"),
            (_, _, Some(c)) => format!("curve of {} points", c.x.len()),
            _ => String::new(),
        };
        t.push_str(&format!(
            "\n| {} | {} | {} | {value} | {} |",
            o.id,
            o.observable.name(),
            crate::discrepancy::residuals::conditions_in_words(&o.conditions),
            o.unit
        ));
    }
    t
}

/// The candidates of `replicate discover --candidates`: the named catalog mechanisms, or every
/// one when none is named; the error is the first name that is not in the catalog.
pub fn candidates(names: &[String]) -> Result<Vec<Mechanism>, CatalogError> {
    if names.is_empty() {
        return Ok(Mechanism::ALL.to_vec());
    }
    names.iter().map(|c| Mechanism::from_name(c)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_recordings_table_has_a_row_per_observation() {
        let file =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/recordings/paper-experiment.yaml");
        let r = crate::discrepancy::load(&file).unwrap();
        let t = recordings_table(&file, &r);
        let lines: Vec<&str> = t.lines().collect();
        assert_eq!(
            lines[0],
            format!("{}: 3 observations, valid", file.display())
        );
        assert_eq!(lines[1], "| id | observable | conditions | value | unit |");
        assert_eq!(lines.len(), 3 + 3);
        assert!(
            lines[3].starts_with("| repose-45-75-exp | angle_of_repose | "),
            "{}",
            lines[3]
        );
        assert!(lines[3].ends_with(" | 25.6 ± 0.7 | deg |"), "{}", lines[3]);
    }

    #[test]
    fn no_candidates_named_means_the_whole_catalog() {
        assert_eq!(candidates(&[]).unwrap(), Mechanism::ALL.to_vec());
        let one = candidates(&["fines".to_string()]).unwrap();
        assert_eq!(one, vec![Mechanism::Fines]);
        let e = candidates(&["fines".into(), "magic".into()]).unwrap_err();
        assert!(
            e.to_string().starts_with("`magic` is not in the catalog"),
            "{e}"
        );
    }
}
