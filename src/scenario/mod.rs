//! Scenarios: the paper's experiments in silico, and the files `replicate sim` reads.
//!
//! - [`file`]: the explicit scenario file (materials, particles, walls, run control);
//! - [`rake`]: the raking experiment (Figs. 9–12);
//! - [`drop`]: the angle-of-repose experiment (Table 1), by funnel or lifted cylinder;
//! - `experiment`: what the two share (the [`Experiment`] trait, the powder-on-steel engine
//!   specification, the lattice block of powder), below both;
//! - [`error`]: why a raking or angle-of-repose specification cannot be simulated ([`SpecError`]),
//!   a checkpoint not used ([`CheckpointError`]), a run failed ([`RunError`]), a scenario file
//!   not read ([`FileError`]) or one that gives no bed measurement ([`BedScenarioError`]).
//!
//! A scenario file with `kind: rake` or `kind: drop` holds a [`rake::RakeSpec`] or
//! [`drop::DropSpec`] (besides `kind`); without `kind` it is an explicit [`file::SimFile`].

pub mod checkpoint;
pub mod drop;
pub mod error;
mod experiment;
pub mod file;
pub mod rake;

pub use checkpoint::Checkpointer;
pub use drop::{DropResult, DropSpec, PourMethod};
pub use error::{BedScenarioError, CheckpointError, FileError, MethodError, RunError, SpecError};
pub use experiment::Experiment;
pub use file::{KeyError, Scenario, SimFile, parse};
pub use rake::{RakeResult, RakeSpec};

pub use crate::analysis::measure::{BED_CELL, BedMeasure, measure_bed};

/// A scenario file of any kind.
pub enum AnyScenario {
    Explicit(Box<SimFile>),
    Rake(Box<RakeSpec>),
    Drop(Box<DropSpec>),
}

fn typed<T: serde::de::DeserializeOwned>(text: &str) -> Result<T, KeyError> {
    // No line: `text` is the file re-serialised without its `kind`, whose lines are not the
    // file's; [`read_any`] finds the key's line in the file as written.
    crate::yaml::from_str(text).map_err(|e| KeyError {
        message: e.message,
        key: e.key,
        line: None,
    })
}

/// Parses a scenario file, dispatching on its `kind` key.
pub fn parse_any(text: &str) -> Result<AnyScenario, KeyError> {
    let value: serde_yaml::Value = serde_yaml::from_str(text).map_err(|e| KeyError {
        key: "(top level)".into(),
        message: e.to_string(),
        line: e.location().map(|l| l.line()),
    })?;
    let kind = value
        .get("kind")
        .and_then(|k| k.as_str())
        .map(str::to_string);
    let strip = |mut v: serde_yaml::Value| {
        if let Some(m) = v.as_mapping_mut() {
            m.remove("kind");
        }
        serde_yaml::to_string(&v).expect("re-serialising parsed YAML")
    };
    match kind.as_deref() {
        None => Ok(AnyScenario::Explicit(Box::new(parse(text)?))),
        Some("rake") => Ok(AnyScenario::Rake(Box::new(typed(&strip(value))?))),
        Some("drop") => Ok(AnyScenario::Drop(Box::new(typed(&strip(value))?))),
        Some(other) => Err(KeyError {
            line: crate::yaml::line_of(text, "kind"),
            key: "kind".into(),
            message: format!(
                "`{other}` is not a scenario kind: use rake, drop, or no `kind` for an explicit file"
            ),
        }),
    }
}

/// Reads and parses a scenario file of any kind ([`parse_any`]): its text and its scenario.
pub fn read_any(path: &std::path::Path) -> Result<(String, AnyScenario), FileError> {
    let text = std::fs::read_to_string(path).map_err(|error| FileError::Read {
        path: path.to_path_buf(),
        error,
    })?;
    let parsed = parse_any(&text).map_err(FileError::in_file(path, &text))?;
    Ok((text, parsed))
}

/// The bed measurement of a raking scenario file (`kind: rake`), as its run measures it: the
/// platform `[0, length] × [0, width]` and the gap as layer height (`replicate measure bed`).
pub fn bed_measurement(
    path: &std::path::Path,
) -> Result<crate::analysis::Measurement, BedScenarioError> {
    let (_, parsed) = read_any(path)?;
    let AnyScenario::Rake(spec) = parsed else {
        return Err(BedScenarioError::NotRake {
            path: path.to_path_buf(),
        });
    };
    Ok(crate::analysis::Measurement::Bed {
        region: crate::analysis::Region::from_bounds([0.0, spec.length, 0.0, spec.width]),
        layer_height: spec.gap,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The error of a scenario file, as `read_any` reports it.
    fn file_error(text: &str) -> String {
        let path = std::path::Path::new("s.yaml");
        match parse_any(text).map_err(FileError::in_file(path, text)) {
            Err(e) => e.to_string(),
            Ok(_) => panic!("{text} parsed"),
        }
    }

    #[test]
    fn scenario_file_errors_name_the_line_of_the_file_as_written() {
        // A `kind: rake` file is read without its `kind`; the line is still the file's.
        let e = file_error("# a raking run\nkind: rake\n\ncount: 10\nspeed: fast\n");
        assert!(e.starts_with("in s.yaml, line 5: speed: "), "{e}");
        // An explicit file: the parser's line.
        let e = file_error("duration: 1.0\n\nwalls: 3\n");
        assert!(e.starts_with("in s.yaml, line 3: walls"), "{e}");
        // A kind that does not exist, and a syntax error.
        let e = file_error("\nkind: stir\n");
        assert!(e.starts_with("in s.yaml, line 2: kind: `stir`"), "{e}");
        let e = file_error("kind: rake\ncount: [1,\n");
        assert!(e.contains("line "), "{e}");
    }
}
