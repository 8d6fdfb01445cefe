//! Load errors of DBC files.
//!
//! Why every variant carries the file and (where it can be known) the line:
//! a daemon that refuses to start must tell the operator exactly where the
//! vehicle description is wrong, and the DBC parser reports positions only
//! for syntax errors, so semantic errors are located by finding the offending
//! `BO_`/`SG_` line in the text ourselves.

use std::fmt;

/// A DBC file could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum DbcError {
    /// The file could not be read.
    #[error("{file}: cannot read: {source}")]
    Io {
        /// The path as given.
        file: String,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The text does not follow the DBC grammar.
    #[error("{file}:{line}:{column}: DBC syntax error: {message}")]
    Syntax {
        /// The path or origin name.
        file: String,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// What the parser expected.
        message: String,
    },
    /// The text parses but describes something absd cannot compile.
    #[error("{file}{line}: {message}", line = LineSuffix(*line))]
    Invalid {
        /// The path or origin name.
        file: String,
        /// 1-based line, when it could be located.
        line: Option<usize>,
        /// What is wrong, naming the message and signal.
        message: String,
    },
}

impl DbcError {
    /// The file or origin the error refers to.
    pub fn file(&self) -> &str {
        match self {
            DbcError::Io { file, .. }
            | DbcError::Syntax { file, .. }
            | DbcError::Invalid { file, .. } => file,
        }
    }

    /// The 1-based line, if known.
    pub fn line(&self) -> Option<usize> {
        match self {
            DbcError::Io { .. } => None,
            DbcError::Syntax { line, .. } => Some(*line),
            DbcError::Invalid { line, .. } => *line,
        }
    }
}

/// Something in a DBC file that absd loads around: the file stays usable,
/// and the message the warning names is not decoded (a layout absd cannot
/// represent, an identifier no frame can have) or is told apart from
/// another by its identifier (two messages with one name).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DbcWarning {
    /// The path or origin name.
    pub file: String,
    /// 1-based line, when it could be located.
    pub line: Option<usize>,
    /// What absd does about what, naming the message (and signal).
    pub message: String,
}

impl fmt::Display for DbcWarning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}{}: {}",
            self.file,
            LineSuffix(self.line),
            self.message
        )
    }
}

struct LineSuffix(Option<usize>);

impl fmt::Display for LineSuffix {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.0 {
            Some(l) => write!(f, ":{l}"),
            None => Ok(()),
        }
    }
}

/// 1-based line of the first line containing `needle` as a whole token, if any.
pub(crate) fn line_of_token(text: &str, needle: &str) -> Option<usize> {
    if needle.is_empty() {
        return None;
    }
    text.lines()
        .position(|l| {
            l.split(|c: char| c.is_whitespace() || ":;|@(),[]\"".contains(c))
                .any(|t| t == needle)
        })
        .map(|i| i + 1)
}

/// 1-based line of `SG_ <signal>` in the message whose `BO_` line is line
/// `bo_line` (1-based), if any.
pub(crate) fn line_of_signal(text: &str, bo_line: usize, signal: &str) -> Option<usize> {
    for (i, l) in text.lines().enumerate().skip(bo_line) {
        let mut toks = l.split_whitespace();
        match toks.next() {
            Some("SG_") if toks.next() == Some(signal) => return Some(i + 1),
            Some("SG_") | None => {}
            Some(_) if !l.starts_with(char::is_whitespace) => return None,
            Some(_) => {}
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn locates_lines() {
        let t = "VERSION \"\"\nBO_ 1 A: 8 X\n SG_ S1 : 0|8@1+ (1,0) [0|0] \"\" X\nBO_ 2 B: 8 X\n SG_ S1 : 0|8@1+ (1,0) [0|0] \"\" X\n SG_ S2 : 8|8@1+ (1,0) [0|0] \"\" X\n";
        assert_eq!(line_of_signal(t, 4, "S1"), Some(5));
        assert_eq!(line_of_signal(t, 2, "S1"), Some(3));
        assert_eq!(line_of_signal(t, 4, "S2"), Some(6));
        assert_eq!(line_of_signal(t, 2, "S2"), None, "S2 belongs to B");
        assert_eq!(line_of_token(t, "B"), Some(4));
        let e = DbcError::Invalid {
            file: "x.dbc".into(),
            line: Some(4),
            message: "bad".into(),
        };
        assert_eq!(e.to_string(), "x.dbc:4: bad");
        let e = DbcError::Invalid {
            file: "x.dbc".into(),
            line: None,
            message: "bad".into(),
        };
        assert_eq!(e.to_string(), "x.dbc: bad");
    }
}
