//! One line to stderr in one `write(2)`: the processes of a launch share the launcher's stderr,
//! and std's `eprintln!` writes a formatted line piece by piece, so two processes reporting at
//! the same moment interleaved mid-line ("pbt-driver-host[module pbt-driver-host[module 21]: ]").
//! A pipe write of at most `PIPE_BUF` (4096) bytes is atomic.

use std::fmt;
use std::io::Write;

/// Writes `args` and a newline to stderr as one write (errors are dropped, like `eprintln!`
/// would panic on them: a process must not die because its stderr closed).
pub fn line(args: fmt::Arguments<'_>) {
    let mut text = fmt::format(args);
    text.push('\n');
    let _ = std::io::stderr().lock().write_all(text.as_bytes());
}

/// `eprintln!` whose line reaches stderr in one write (see [`line`](crate::stderr::line)).
#[macro_export]
macro_rules! say {
    ($($arg:tt)*) => {
        $crate::stderr::line(::std::format_args!($($arg)*))
    };
}
