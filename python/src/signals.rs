//! Keeping the interpreter's signal handlers. iceoryx2 installs handlers of its own for SIGINT,
//! SIGTERM, SIGTSTP and a dozen more the first time a process waits on a node, and never gives
//! them back; in a Python process that would end Ctrl-C (KeyboardInterrupt) and Ctrl-Z for the
//! rest of the session. So the package makes that first node under a guard that puts every
//! handler back; iceoryx2 installs its handlers once per process, so later nodes leave them
//! alone. Interruption then reaches the run through Python (`check_signals`), as everywhere else.

use std::sync::Once;

const SIGNALS: std::ops::Range<libc::c_int> = 1..32;

struct Saved(Vec<(libc::c_int, libc::sigaction)>);

impl Saved {
    fn now() -> Saved {
        let mut saved = Vec::new();
        for signal in SIGNALS {
            if signal == libc::SIGKILL || signal == libc::SIGSTOP {
                continue;
            }
            // SAFETY: sigaction with a null new action only reads the current one into `old`.
            let mut old: libc::sigaction = unsafe { std::mem::zeroed() };
            if unsafe { libc::sigaction(signal, std::ptr::null(), &mut old) } == 0 {
                saved.push((signal, old));
            }
        }
        Saved(saved)
    }
}

impl Drop for Saved {
    fn drop(&mut self) {
        for (signal, action) in &self.0 {
            // SAFETY: puts back an action read from the kernel by `Saved::now`.
            unsafe { libc::sigaction(*signal, action, std::ptr::null_mut()) };
        }
    }
}

/// Lets iceoryx2 install its signal handlers in this process now, and puts the previous ones
/// back. Call before the first iceoryx2 node of the process is made.
pub fn keep_handlers(scope: &irlab::ipc::Scope) -> anyhow::Result<()> {
    static DONE: Once = Once::new();
    let mut result = Ok(());
    DONE.call_once(|| {
        let _saved = Saved::now();
        result = scope
            .node(&format!("irlab-python-{}", std::process::id()))
            .map(drop);
    });
    result
}
