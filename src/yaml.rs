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

/// Deserialises YAML text into `T`, naming the key path of any error.
pub fn from_str<T: DeserializeOwned>(text: &str) -> Result<T, YamlError> {
    let de = serde_yaml::Deserializer::from_str(text);
    serde_path_to_error::deserialize(de).map_err(|e| {
        let key = e.path().to_string();
        let inner = e.into_inner();
        YamlError {
            key,
            message: inner.to_string(),
            line: inner.location().map(|l| l.line()),
        }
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
    for (name, idx) in parts {
        let mut hit = None;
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
    fn an_error_names_its_key_and_line() {
        let text = "a:\n  gaps:\n    - 1.0\n    - x\n";
        let e = from_str::<Outer>(text).unwrap_err();
        assert_eq!(e.key, "a.gaps[1]");
        assert_eq!(e.line, Some(4));
        assert_eq!(line_of(text, "a.gaps[1]"), Some(4));
        assert_eq!(line_of(text, "a.gaps"), Some(2));
        assert_eq!(line_of(text, "b"), None);
    }

    #[test]
    fn an_unknown_key_is_named_with_its_parent() {
        let e = from_str::<Outer>("a:\n  gaps: []\n  gapz: 1\n").unwrap_err();
        assert_eq!(e.key, "a.gapz");
        assert!(e.message.contains("unknown field `gapz`"), "{}", e.message);
    }
}
