//! The errors every layer may end a command with, and the exit code each means: bad input (2),
//! an interruption (130), anything else (1). Defined here, below the library modules that raise
//! them (`sweep`, `advice`, `reproduce`), so that none of them depends on the command line.

use std::fmt;

/// An error the user fixes by changing the input (a value, a file, a directory): exit code 2.
#[derive(Debug)]
pub struct InputError(pub String);

impl fmt::Display for InputError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for InputError {}

/// Wraps a message as an input error.
pub fn input_error(message: impl fmt::Display) -> anyhow::Error {
    InputError(message.to_string()).into()
}

/// A command stopped by SIGINT or SIGTERM: exit code 130. The message says what was kept.
#[derive(Debug)]
pub struct Interrupted(pub String);

impl fmt::Display for Interrupted {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for Interrupted {}

/// Exit code for an error: 2 for bad input, 130 for an interruption, 1 for anything else.
pub fn exit_code(err: &anyhow::Error) -> u8 {
    if err.downcast_ref::<InputError>().is_some() {
        2
    } else if err.downcast_ref::<Interrupted>().is_some() {
        130
    } else {
        1
    }
}

/// The one line an error is reported with: the message and its causes, each cause once. A
/// cause whose text its parent already holds (`cannot write F: No space left on device`, then
/// the `io::Error` itself) is not repeated.
pub fn one_line(err: &anyhow::Error) -> String {
    let mut line = String::new();
    for cause in err.chain() {
        let text = cause.to_string();
        if text.is_empty() || line.contains(&text) {
            continue;
        }
        if !line.is_empty() {
            line.push_str(": ");
        }
        line.push_str(&text);
    }
    line.replace('\n', " ")
}

#[cfg(test)]
mod tests {
    use super::*;
    use anyhow::Context;

    #[test]
    fn a_cause_already_in_its_message_is_said_once() {
        let io = std::io::Error::from_raw_os_error(libc::ENOSPC);
        let shown = io.to_string();
        let err = Err::<(), _>(io)
            .context(format!("cannot write out/episodes.csv: {shown}"))
            .context("writing the results")
            .unwrap_err();
        assert_eq!(
            one_line(&err),
            format!("writing the results: cannot write out/episodes.csv: {shown}")
        );
        assert_eq!(one_line(&input_error("a\nb")), "a b");
    }
}
