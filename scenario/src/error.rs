//! What is wrong with a scenario file, in the project's form: the file, then the line and
//! column or the field, then what was expected.

/// A scenario file that cannot be used. Display: `FILE: line L column C: field `x`: …`.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    #[error("{file}: cannot read: {error}")]
    Io { file: String, error: std::io::Error },
    #[error("{file}: {}{message}", location_prefix(*line, *column))]
    Parse {
        file: String,
        line: Option<usize>,
        column: Option<usize>,
        message: String,
    },
    #[error("{file}: --set {set}: {message}")]
    Override {
        file: String,
        set: String,
        message: String,
    },
    #[error("{file}: field `{field}`: expected {expected}")]
    Invalid {
        file: String,
        field: String,
        expected: String,
    },
}

fn location_prefix(line: Option<usize>, column: Option<usize>) -> String {
    match (line, column) {
        (Some(l), Some(c)) => format!("line {l} column {c}: "),
        (Some(l), None) => format!("line {l}: "),
        _ => String::new(),
    }
}

impl ScenarioError {
    /// yaml_serde renders "path: message at line L column C"; reshape it to the project's
    /// form ("line L column C: field `path`: message"), the location taken from the error.
    pub(crate) fn parse(file: &str, e: &yaml_serde::Error) -> ScenarioError {
        let (line, column) = match e.location() {
            Some(loc) => (Some(loc.line()), Some(loc.column())),
            None => (None, None),
        };
        let mut message = e.to_string();
        if let Some(at) = message.rfind(" at line ") {
            message.truncate(at);
        }
        // A leading "groups[1].speed: " is the path to the field; unknown-field errors name
        // the offending key themselves.
        if let Some((path, rest)) = message.split_once(": ")
            && !path.contains(' ')
            && !path.is_empty()
        {
            message = format!("field `{path}`: {rest}");
        }
        ScenarioError::Parse {
            file: file.to_string(),
            line,
            column,
            message,
        }
    }
}
