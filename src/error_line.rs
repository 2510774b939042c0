//! An error and its causes as one line, each thing said once.
//!
//! anyhow's `{:#}` joins every cause with ": ". Two habits then repeat text:
//! a library error that shows its source in its own message and also
//! returns it from `source()` ("F: Is a directory (os error 21): Is a
//! directory (os error 21)"), and a context that names what the cause
//! names already ("--log F: F: No such file"). [`one_line`] drops a cause
//! whose text has been said, merges a cause that begins with the text its
//! context ends with, and drops a part that repeats the part before it
//! within one message ("F: F: reason", formatted by hand).

/// `e` and its causes as one line, with no part said twice.
pub fn one_line(e: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        let text = text.trim();
        if text.is_empty() || out.contains(text) {
            continue;
        }
        if out.is_empty() {
            out.push_str(text);
            continue;
        }
        let k = overlap(&out, text);
        if k == 0 {
            out.push_str(": ");
        }
        out.push_str(&text[k..]);
    }
    collapse_repeats(&out)
}

/// `s` without any ": "-separated part that the part before it ends with,
/// as a whole ("F: F: reason", "--log F: F: reason").
fn collapse_repeats(s: &str) -> String {
    let mut parts: Vec<&str> = Vec::new();
    for p in s.split(": ") {
        let said = parts.last().is_some_and(|last| {
            last.strip_suffix(p)
                .is_some_and(|before| before.is_empty() || before.ends_with(' '))
        });
        if !said {
            parts.push(p);
        }
    }
    parts.join(": ")
}

/// The length of the longest head of `text`, ending right before one of its
/// ": " separators, that `out` ends with as a whole word; 0 if none.
fn overlap(out: &str, text: &str) -> usize {
    let mut best = 0;
    for (k, _) in text.match_indices(": ") {
        let head = &text[..k];
        let Some(before) = out.strip_suffix(head) else {
            continue;
        };
        if before.is_empty() || before.ends_with(' ') || before.ends_with(':') {
            best = k;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use anyhow::Context;

    /// A library error in the style that repeats its source.
    #[derive(Debug, thiserror::Error)]
    #[error("{path}: {source}")]
    struct FileError {
        path: String,
        source: std::io::Error,
    }

    fn io(kind: std::io::ErrorKind, text: &str) -> std::io::Error {
        std::io::Error::new(kind, text)
    }

    #[test]
    fn a_source_shown_in_the_message_is_not_repeated() {
        let e = anyhow::Error::new(FileError {
            path: "/tmp".into(),
            source: io(std::io::ErrorKind::IsADirectory, "Is a directory (os error 21)"),
        });
        assert_eq!(
            format!("{e:#}"),
            "/tmp: Is a directory (os error 21): Is a directory (os error 21)"
        );
        assert_eq!(one_line(&e), "/tmp: Is a directory (os error 21)");
    }

    #[test]
    fn a_context_that_names_the_same_file_is_merged() {
        let inner = FileError {
            path: "/x/run.mcap".into(),
            source: io(
                std::io::ErrorKind::NotFound,
                "No such file or directory (os error 2)",
            ),
        };
        let e = Err::<(), _>(inner).context("--log /x/run.mcap").err();
        let e = e.unwrap_or_else(|| panic!("an error"));
        assert_eq!(
            one_line(&e),
            "--log /x/run.mcap: No such file or directory (os error 2)"
        );
        let e = Err::<(), _>(FileError {
            path: "/tmp".into(),
            source: io(std::io::ErrorKind::IsADirectory, "Is a directory"),
        })
        .context("/tmp")
        .err()
        .unwrap_or_else(|| panic!("an error"));
        assert_eq!(one_line(&e), "/tmp: Is a directory");
    }

    #[test]
    fn a_part_repeated_within_one_message_is_said_once() {
        let e = anyhow::anyhow!("/tmp/x: /tmp/x: Is a directory (os error 21)");
        assert_eq!(one_line(&e), "/tmp/x: Is a directory (os error 21)");
        let e = anyhow::anyhow!("--log /x/r.mcap: /x/r.mcap: No such file");
        assert_eq!(one_line(&e), "--log /x/r.mcap: No such file");
        // A part that merely ends like the next one begins is kept.
        let e = anyhow::anyhow!("bitmap: map: bad");
        assert_eq!(one_line(&e), "bitmap: map: bad");
        // Equal parts that are not neighbours are different statements.
        let e = anyhow::anyhow!("axis x: 5 um: axis x");
        assert_eq!(one_line(&e), "axis x: 5 um: axis x");
    }

    #[test]
    fn distinct_causes_are_all_kept_in_order() {
        let e = Err::<(), _>(io(std::io::ErrorKind::Other, "disk full"))
            .context("writing frame 3")
            .context("the log")
            .err()
            .unwrap_or_else(|| panic!("an error"));
        assert_eq!(one_line(&e), "the log: writing frame 3: disk full");
        // A context that ends with a word the cause begins with, but not a whole one, is kept.
        let e = Err::<(), _>(io(std::io::ErrorKind::Other, "map: bad"))
            .context("bitmap")
            .err()
            .unwrap_or_else(|| panic!("an error"));
        assert_eq!(one_line(&e), "bitmap: map: bad");
    }
}
