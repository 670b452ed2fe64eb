//! Command-line behaviour that needs the built binary: a closed output pipe.

use std::process::{Command, Stdio};

#[test]
fn a_closed_stdout_pipe_ends_the_process_quietly() {
    // The read end is closed before the child starts, so its first write fails with EPIPE.
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let out = Command::new(env!("CARGO_BIN_EXE_bico"))
        .args(["bench", "solver", "--reps", "1"])
        .stdout(writer)
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_eq!(out.status.code(), Some(0), "{stderr}");
}
