//! YAML loading with the key path and line of an error: the one deserialising routine of every
//! YAML file the crate reads (`pipeline.yaml`, `bands.yaml`, scenario files), each of which says
//! the file in its own error type.

use serde::de::DeserializeOwned;

/// A YAML file that does not fit its type: the key path of the error (`stages.a.gaps[1]`, `.`
/// at the top level), the parser's message, and its line when the parser knows it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{key}: {message}")]
pub struct YamlError {
    pub key: String,
    pub message: String,
    pub line: Option<usize>,
}

/// A YAML file that cannot be read, or whose text does not fit its type (the key path and the
/// parser's message); both name the file.
#[derive(Debug, thiserror::Error)]
pub enum FileError {
    /// The file cannot be read.
    #[error("reading {}: {error}", .path.display())]
    Read {
        path: std::path::PathBuf,
        error: std::io::Error,
    },
    /// The text does not fit the type.
    #[error("{}: {error}", .path.display())]
    Yaml {
        path: std::path::PathBuf,
        error: YamlError,
    },
}

/// Reads a YAML file into `T`: [`from_str`] of its text, the file named in every error. (The
/// pipeline, scenario and recordings files keep their own loaders: their errors also carry the
/// line of an unknown key or the observation it belongs to.)
pub fn load<T: DeserializeOwned>(path: &std::path::Path) -> Result<T, FileError> {
    let text = std::fs::read_to_string(path).map_err(|error| FileError::Read {
        path: path.to_path_buf(),
        error,
    })?;
    from_str(&text).map_err(|error| FileError::Yaml {
        path: path.to_path_buf(),
        error,
    })
}

/// Deserialises YAML text into `T`, naming the key path of any error. The text is parsed as
/// YAML first, so that a syntax error (a bad indent, an unclosed bracket) is reported as itself
/// at its line, not as the type error the typed pass would meet before reaching it (a key
/// indented too far reads as a missing field of its parent). The message does not repeat the
/// key path (or its parent's) that the parser puts in front of it.
pub fn from_str<T: DeserializeOwned>(text: &str) -> Result<T, YamlError> {
    if text.lines().all(|l| {
        let t = l.trim();
        t.is_empty() || t.starts_with('#')
    }) {
        return Err(YamlError {
            key: ".".into(),
            message: "the file is empty (only blank lines and comments)".into(),
            line: None,
        });
    }
    if let Err(e) = serde_yaml::from_str::<serde_yaml::Value>(text) {
        // The parser's message for a tab ("found character that cannot start any token")
        // does not say what to change.
        let tab = text
            .lines()
            .position(|l| {
                l.chars()
                    .take_while(|c| c.is_whitespace())
                    .any(|c| c == '\t')
            })
            .map(|i| {
                format!(
                    " (line {} indents with a tab: YAML indents with spaces only, replace the \
                     tab with spaces)",
                    i + 1
                )
            })
            .unwrap_or_default();
        return Err(YamlError {
            key: ".".into(),
            message: format!("not valid YAML: {e}{tab}"),
            line: e.location().map(|l| l.line()),
        });
    }
    let de = serde_yaml::Deserializer::from_str(text);
    serde_path_to_error::deserialize(de).map_err(|e| {
        let key = e.path().to_string();
        let inner = e.into_inner();
        let mut message = inner.to_string();
        // yaml_serde starts its message with the path, or with its parent's for an unknown
        // key: the key is said once, in `key`.
        if let Some((head, tail)) = message.split_once(": ")
            && !head.contains(' ')
            && key.starts_with(head)
        {
            message = tail.to_string();
        }
        // The position is `line`; the message does not end with it again (" at line 3 column
        // 8"), so that a caller that parsed a rewritten text can drop a position that is not
        // the file's.
        let line = inner.location().map(|l| l.line());
        if line.is_some()
            && let Some(i) = message.rfind(" at line ")
        {
            message.truncate(i);
        }
        YamlError { message, key, line }
    })
}

/// The line of a dotted key path (`stages.rake_speed_gap.gaps[1]`) in block-style YAML text,
/// found by walking the indentation (written here: YAML parsers keep no positions for values).
pub fn line_of(text: &str, path: &str) -> Option<usize> {
    let mut parts: Vec<(String, Option<usize>)> = Vec::new();
    for seg in path.split('.') {
        let (name, idx) = match seg.find('[') {
            Some(i) => (seg[..i].to_string(), seg[i + 1..seg.len() - 1].parse().ok()),
            None => (seg.to_string(), None),
        };
        parts.push((name, idx));
    }
    let lines: Vec<&str> = text.lines().collect();
    let (mut from, mut indent_min, mut found) = (0usize, 0usize, None);
    for (depth, (name, idx)) in parts.into_iter().enumerate() {
        let mut hit = None;
        // A key of a flow map on its parent's line (`method: {method: funnel, drop_ratio: 1}`).
        if depth > 0
            && (lines[from].contains(&format!("{{{name}:"))
                || lines[from].contains(&format!(", {name}:")))
        {
            found = Some(from);
            continue;
        }
        for (k, l) in lines.iter().enumerate().skip(from) {
            let t = l.trim_start();
            if t.starts_with('#') || t.is_empty() {
                continue;
            }
            let ind = l.len() - t.len();
            if ind < indent_min && k > from {
                break;
            }
            if ind >= indent_min
                && (t.starts_with(&format!("{name}:"))
                    || t.starts_with(&format!("\"{name}\":"))
                    || t.starts_with(&format!("'{name}':"))
                    || t.contains(&format!(" {name}:"))
                    || t.contains(&format!("{{{name}:")))
            {
                hit = Some((k, ind));
                break;
            }
        }
        let (k, ind) = hit?;
        found = Some(k);
        from = k;
        indent_min = ind + 1;
        if let Some(i) = idx {
            // Flow list on the same line, or the i-th `- ` item below.
            if lines[k].contains('[') {
                continue;
            }
            let mut seen = 0;
            for (j, l) in lines.iter().enumerate().skip(k + 1) {
                let t = l.trim_start();
                if t.starts_with("- ") {
                    if seen == i {
                        found = Some(j);
                        from = j;
                        break;
                    }
                    seen += 1;
                }
            }
        }
    }
    found.map(|k| k + 1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Outer {
        a: Inner,
    }

    #[derive(Debug, serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Inner {
        gaps: Vec<f64>,
    }

    #[test]
    fn a_syntax_error_is_reported_as_itself_at_its_line_and_a_type_error_names_its_key_once() {
        // `gaps` indented one space too far: YAML's error at line 3, not "missing field".
        let text = "a:\n  gaps:\n   - 1.0\n  - 2.0\n";
        let e = from_str::<Outer>(text).unwrap_err();
        assert_eq!(e.key, ".");
        assert!(e.message.starts_with("not valid YAML: "), "{}", e.message);
        assert_eq!(e.line, Some(4), "{}", e.message);
        assert!(!e.message.contains("tab"), "{}", e.message);
        // A tab in an indent: the message says which line and what to change.
        let e = from_str::<Outer>("a:\n  gaps:\n\t- 1.0\n").unwrap_err();
        assert!(
            e.message
                .ends_with("(line 3 indents with a tab: YAML indents with spaces only, replace the tab with spaces)"),
            "{}",
            e.message
        );
        let e = from_str::<Outer>("# nothing here\n\n").unwrap_err();
        assert_eq!(
            e.message,
            "the file is empty (only blank lines and comments)"
        );
        let e = from_str::<Outer>("a:\n  gaps: [1.0, x]\n").unwrap_err();
        assert_eq!(e.key, "a.gaps[1]");
        assert!(!e.message.contains("a.gaps"), "{}", e.message);
        assert!(e.message.starts_with("invalid type"), "{}", e.message);
    }

    #[test]
    fn an_error_names_its_key_and_line() {
        let text = "a:\n  gaps:\n    - 1.0\n    - x\n";
        let e = from_str::<Outer>(text).unwrap_err();
        assert_eq!(e.key, "a.gaps[1]");
        assert_eq!(e.line, Some(4));
        // The position is said once, in `line`, not again at the end of the message.
        assert!(!e.message.contains("line"), "{}", e.message);
        assert_eq!(line_of(text, "a.gaps[1]"), Some(4));
        assert_eq!(line_of(text, "a.gaps"), Some(2));
        assert_eq!(line_of(text, "b"), None);
        let flow = "s:\n  method: {method: cylinder, lift_speed: 0.01}\n  after: 1\n";
        assert_eq!(line_of(flow, "s.method.lift_speed"), Some(2));
        assert_eq!(line_of(flow, "s.method.method"), Some(2));
        assert_eq!(line_of(flow, "s.after"), Some(3));
        let quoted = "e:\n  \"45-75\": [25.6, 0.7]\n  '75-106': [26.2, 0.2]\n";
        assert_eq!(line_of(quoted, "e.45-75"), Some(2));
        assert_eq!(line_of(quoted, "e.75-106"), Some(3));
    }

    #[test]
    fn an_unknown_key_is_named_with_its_parent() {
        let e = from_str::<Outer>("a:\n  gaps: []\n  gapz: 1\n").unwrap_err();
        assert_eq!(e.key, "a.gapz");
        assert!(e.message.contains("unknown field `gapz`"), "{}", e.message);
    }
}
