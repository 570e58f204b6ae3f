//! One line for an error and its causes, as the command-line tools print them.

use std::error::Error;

/// `error` and each of its causes, joined by `": "`; a cause whose words the line already ends
/// with is left out (an error that prints its source, and also returns it as its source,
/// would otherwise say the same thing twice).
pub fn one_line(error: &(dyn Error + 'static)) -> String {
    let mut line = error.to_string();
    let mut cause = error.source();
    while let Some(next) = cause {
        let text = next.to_string();
        if !line.ends_with(&text) {
            line = format!("{line}: {text}");
        }
        cause = next.source();
    }
    line
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug)]
    struct Wrapped(&'static str, Option<std::io::Error>);

    impl std::fmt::Display for Wrapped {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.write_str(self.0)
        }
    }

    impl Error for Wrapped {
        fn source(&self) -> Option<&(dyn Error + 'static)> {
            self.1.as_ref().map(|e| e as _)
        }
    }

    #[test]
    fn causes_are_joined_once_each() {
        let os = || std::io::Error::other("No such file");
        let repeats = Wrapped("a.tfrecord: No such file", Some(os()));
        assert_eq!(one_line(&repeats), "a.tfrecord: No such file");
        let adds = Wrapped("reading a.tfrecord", Some(os()));
        assert_eq!(one_line(&adds), "reading a.tfrecord: No such file");
        assert_eq!(one_line(&Wrapped("alone", None)), "alone");
    }
}
