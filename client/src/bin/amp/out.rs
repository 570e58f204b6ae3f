//! Standard output that a closed pipe ends quietly: `amp predict ... | head` stops when the
//! reader has had enough, with status 0 and no message, as `ls | head` does. (The standard
//! `println!` panics there.)

use std::io::{ErrorKind, Write};

/// The reader of standard output went away.
#[derive(Debug, thiserror::Error)]
#[error("standard output was closed")]
pub(crate) struct Closed;

/// Writes `args` to standard output; a closed pipe is [`Closed`].
pub(crate) fn write(args: std::fmt::Arguments<'_>) -> anyhow::Result<()> {
    match std::io::stdout().lock().write_fmt(args) {
        Err(e) if e.kind() == ErrorKind::BrokenPipe => Err(Closed.into()),
        other => Ok(other?),
    }
}

/// `println!` through [`write`], returning from the enclosing function on an error.
macro_rules! outln {
    ($($arg:tt)*) => {
        $crate::out::write(format_args!("{}\n", format_args!($($arg)*)))?
    };
}

/// `print!` through [`write`].
macro_rules! out {
    ($($arg:tt)*) => {
        $crate::out::write(format_args!($($arg)*))?
    };
}

pub(crate) use {out, outln};
