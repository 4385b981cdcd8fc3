//! iceoryx2 set-up shared by every process of one experiment: an isolated configuration derived
//! from the experiment's output directory, the services and how they are sized, and cleanup of
//! what crashed processes leave behind.
//!
//! Every process that names the same output directory (`--out DIR`, `--attach DIR`) derives the
//! same iceoryx2 prefix and root path from the directory's canonical path, and no other
//! experiment uses them: two sweeps on one machine never see each other's services.
//!
//! SIGINT and SIGTERM reach a process through iceoryx2's handler, which keeps the signal until
//! the first wait of any node reads it. `wait` and `request_stop` turn that into one flag for
//! the whole process (`stop_requested`), so every thread and every loop sees the signal, however
//! many nodes the process has.

use anyhow::{Context, anyhow};
use iceoryx2::node::NodeView;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{
    event::PortFactory as EventFactory, publish_subscribe::PortFactory as PubSubFactory,
    request_response::PortFactory as RequestResponseFactory,
};
use irlab_schemas::ipc::{Assignment, EpisodeSums, TrainerHeader, WorkerReport};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// The most worker processes (spawned and attached together) one experiment's services admit.
pub const MAX_WORKERS: usize = 64;
/// Room for the coordinator, advisors and tools beside the workers.
const MAX_NODES: usize = MAX_WORKERS + 16;

/// Event id workers send on the coordinator's wake service.
pub const EVENT_REQUEST: usize = 1;
/// Event id iceoryx2 sends when it finds a dead notifier (a crashed worker or coordinator).
pub const EVENT_NOTIFIER_DEAD: usize = 2;
/// Event id the coordinator sends on the workers' wake service.
pub const EVENT_RESPONSE: usize = 3;

pub type Ipc = ipc::Service;
pub type WorkService = RequestResponseFactory<Ipc, [EpisodeSums], WorkerReport, Assignment, ()>;
pub type TrainerService = PubSubFactory<Ipc, [f32], TrainerHeader>;
pub type WakeService = EventFactory<Ipc>;

static STOP: AtomicBool = AtomicBool::new(false);

/// Whether SIGINT or SIGTERM asked this process to stop (seen by any wait of any thread).
pub fn stop_requested() -> bool {
    STOP.load(Ordering::SeqCst)
}

/// Records that this process was asked to stop: a WaitSet reported a termination request.
pub fn request_stop() {
    STOP.store(true, Ordering::SeqCst);
}

/// Waits on `node` up to `timeout`; false once this process was asked to stop (then at once),
/// or when a signal cut this wait short.
pub fn wait(node: &Node<Ipc>, timeout: Duration) -> bool {
    if stop_requested() {
        return false;
    }
    match node.wait(timeout) {
        Ok(()) => !stop_requested(),
        Err(iceoryx2::node::NodeWaitFailure::TerminationRequest) => {
            request_stop();
            false
        }
        // A signal woke the sleep. If it was SIGINT or SIGTERM, iceoryx2 still holds it and
        // the next wait of any thread reads it as a termination request; a process whose
        // handlers are not iceoryx2's (an interpreter embedding irlab) is not stopped for good.
        Err(iceoryx2::node::NodeWaitFailure::Interrupt) => false,
    }
}

/// CPU time a process has used so far, in clock ticks (user + system, from `/proc/PID/stat`);
/// `None` if there is no such process or no `/proc`.
pub fn process_cpu_ticks(pid: u64) -> Option<u64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // After the command name in parentheses (which may hold spaces): state is field 3, utime
    // and stime are fields 14 and 15.
    let fields: Vec<&str> = stat
        .get(stat.rfind(')')? + 1..)?
        .split_whitespace()
        .collect();
    let ticks = |i: usize| fields.get(i - 3)?.parse::<u64>().ok();
    Some(ticks(14)? + ticks(15)?)
}

/// The node name of the coordinator of an experiment.
pub const COORDINATOR_NODE: &str = "irlab-coordinator";

/// Where one experiment's shared-memory files live.
#[derive(Debug, Clone)]
pub struct Scope {
    /// 16 hex digits: FNV-1a (64-bit) of the output directory's canonical path.
    pub id: String,
    pub dir: PathBuf,
    pub config: Config,
    pub root: PathBuf,
}

impl Scope {
    /// The scope of the experiment writing to `dir`. A directory that does not exist yet has
    /// the scope it will have once made, so that a command can look before it creates anything.
    pub fn for_dir(dir: &Path) -> anyhow::Result<Scope> {
        let canonical = canonical_path(dir)?;
        let id = scope_id(canonical.as_os_str().as_encoded_bytes());
        let root = std::env::temp_dir().join(format!("irlab-{id}"));
        let mut config = Config::default();
        config.global.prefix = FileName::new(format!("irlab_{id}_").as_bytes())
            .map_err(|e| anyhow!("iceoryx2 prefix: {e:?}"))?;
        let mut root_str = root.display().to_string();
        root_str.push('/');
        config.global.set_root_path(
            &iceoryx2::prelude::Path::new(root_str.as_bytes())
                .map_err(|e| anyhow!("iceoryx2 root path {root_str}: {e:?}"))?,
        );
        Ok(Scope {
            id,
            dir: canonical,
            config,
            root,
        })
    }

    /// A node of this scope, named for what the process is.
    ///
    /// SIGINT and SIGTERM are held back while the node is created: iceoryx2 installs its own
    /// handlers then, and a signal arriving halfway would kill the process with a half-made
    /// node that no one can clean up. A signal held back is delivered right after, to
    /// iceoryx2's handler, and the process stops at its next wait.
    pub fn node(&self, name: &str) -> anyhow::Result<Node<Ipc>> {
        let node_name = NodeName::new(name).map_err(|e| anyhow!("node name {name}: {e:?}"))?;
        let _held = HeldSignals::new();
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&self.config)
            .create::<Ipc>()
            .map_err(|e| anyhow!("cannot create the iceoryx2 node {name}: {e:?}"))?;
        // iceoryx2 installs its handlers at the first wait, not with the node: wait once now,
        // while the signals are still held back (a signal it reads is this process's to keep).
        wait(&node, Duration::ZERO);
        Ok(node)
    }

    /// This process's use of the scope: it is tidied when the guard is dropped, on every way
    /// out (an error, a refusal, a signal). Make it before the nodes, so that it outlives them.
    pub fn enter(dir: &Path) -> anyhow::Result<Entered> {
        Ok(Entered(Scope::for_dir(dir)?))
    }

    /// Removes what dead processes of this scope left behind; returns the names of the nodes
    /// cleaned up.
    pub fn clean_dead_nodes(&self) -> Vec<String> {
        let mut dead = Vec::new();
        let _ = Node::<Ipc>::list(&self.config, |state| {
            if let NodeState::Dead(view) = state {
                let name = view
                    .details()
                    .as_ref()
                    .map(|d| d.name().to_string())
                    .unwrap_or_default();
                if view.try_remove_stale_resources().is_ok() {
                    dead.push(name);
                }
            }
            CallbackProgression::Continue
        });
        dead
    }

    /// The live node named `name`, if there is one; a dead one is cleaned up on the way.
    pub fn live_node_id(&self, name: &str) -> Option<u128> {
        let mut found = None;
        let _ = Node::<Ipc>::list(&self.config, |state| {
            let named = |d: &Option<iceoryx2::node::NodeDetails>| {
                d.as_ref().is_some_and(|d| d.name().as_str() == name)
            };
            match state {
                NodeState::Alive(view) if named(view.details()) => {
                    found = Some(view.id().value());
                }
                NodeState::Dead(view) if named(view.details()) => {
                    let _ = view.try_remove_stale_resources();
                }
                _ => {}
            }
            CallbackProgression::Continue
        });
        found
    }

    /// Names of the live nodes of this scope; what dead ones left is removed on the way (one
    /// listing for both: a listing takes the coordinator half a millisecond).
    pub fn live_nodes(&self) -> Vec<String> {
        let mut alive = Vec::new();
        let _ = Node::<Ipc>::list(&self.config, |state| {
            match state {
                NodeState::Alive(view) => alive.push(
                    view.details()
                        .as_ref()
                        .map(|d| d.name().to_string())
                        .unwrap_or_default(),
                ),
                NodeState::Dead(view) => {
                    let _ = view.try_remove_stale_resources();
                }
                _ => {}
            }
            CallbackProgression::Continue
        });
        alive
    }

    /// Shared-memory files of this scope still present in /dev/shm, and files under the root.
    pub fn leftover_files(&self) -> Vec<PathBuf> {
        let prefix = format!("irlab_{}_", self.id);
        let mut files: Vec<PathBuf> = std::fs::read_dir("/dev/shm")
            .into_iter()
            .flatten()
            .flatten()
            .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
            .map(|e| e.path())
            .collect();
        collect_files(&self.root, &mut files);
        files
    }

    /// Tidies up after the last process of the scope: removes the per-domain node counter that
    /// iceoryx2 keeps in /dev/shm, and the root directory's empty folders. Does nothing to what
    /// live processes (an attached advisor, say) still use.
    pub fn tidy(&self) {
        self.clean_dead_nodes();
        if self.live_nodes().is_empty() {
            // SAFETY: no process of this scope is alive; the scope is ours alone.
            let _ = unsafe { iceoryx2::testing::remove_global_mgmt_segment::<Ipc>(&self.config) };
            // What is left belongs to no one: a process killed while it was creating its
            // node leaves files that iceoryx2 cannot attribute to a node, hence not clean.
            for file in self.leftover_files() {
                let _ = std::fs::remove_file(file);
            }
        }
        remove_empty_dirs(&self.root);
    }
}

/// A scope this process uses, tidied when dropped (see `Scope::enter`).
#[derive(Debug)]
pub struct Entered(Scope);

impl std::ops::Deref for Entered {
    type Target = Scope;
    fn deref(&self) -> &Scope {
        &self.0
    }
}

impl Drop for Entered {
    fn drop(&mut self) {
        self.0.tidy();
    }
}

/// FNV-1a, 64-bit, as 16 hex digits: the scope id of a canonical path. (64 bits, so that two
/// directories of one machine do not share a scope; `scripts/advisor.py` computes the same.)
pub fn scope_id(bytes: &[u8]) -> String {
    format!("{:016x}", crate::fileformat::fnv1a(bytes))
}

/// The canonical path `dir` has, or will have once it is made: the canonical path of its
/// nearest existing ancestor, then the rest (which holds no symbolic links, not existing yet).
fn canonical_path(dir: &Path) -> anyhow::Result<PathBuf> {
    let absolute =
        std::path::absolute(dir).with_context(|| format!("cannot resolve {}", dir.display()))?;
    let mut existing = absolute.as_path();
    let mut rest = Vec::new();
    while !existing.exists() {
        let (Some(parent), Some(name)) = (existing.parent(), existing.file_name()) else {
            break;
        };
        rest.push(name.to_owned());
        existing = parent;
    }
    let mut path = existing
        .canonicalize()
        .with_context(|| format!("cannot resolve {}", dir.display()))?;
    path.extend(rest.iter().rev());
    Ok(path)
}

/// SIGINT and SIGTERM blocked on this thread until dropped.
struct HeldSignals {
    previous: libc::sigset_t,
}

impl HeldSignals {
    fn new() -> HeldSignals {
        // SAFETY: sigset_t is plain data; the calls only change this thread's signal mask.
        unsafe {
            let mut set: libc::sigset_t = std::mem::zeroed();
            let mut previous: libc::sigset_t = std::mem::zeroed();
            libc::sigemptyset(&mut set);
            libc::sigaddset(&mut set, libc::SIGINT);
            libc::sigaddset(&mut set, libc::SIGTERM);
            libc::pthread_sigmask(libc::SIG_BLOCK, &set, &mut previous);
            HeldSignals { previous }
        }
    }
}

impl Drop for HeldSignals {
    fn drop(&mut self) {
        // SAFETY: restores the mask saved above.
        unsafe {
            libc::pthread_sigmask(libc::SIG_SETMASK, &self.previous, std::ptr::null_mut());
        }
    }
}

fn collect_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        let path = entry.path();
        if path.is_dir() {
            collect_files(&path, out);
        } else {
            out.push(path);
        }
    }
}

fn remove_empty_dirs(dir: &Path) {
    for entry in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        if entry.path().is_dir() {
            remove_empty_dirs(&entry.path());
        }
    }
    let _ = std::fs::remove_dir(dir);
}

fn service_name(name: &str) -> anyhow::Result<ServiceName> {
    ServiceName::new(name).map_err(|e| anyhow!("service name {name}: {e:?}"))
}

/// The job service; `max_episodes` sizes the first result buffers (they grow if needed).
pub fn work_service(node: &Node<Ipc>) -> anyhow::Result<WorkService> {
    node.service_builder(&service_name("irlab/work")?)
        .request_response::<[EpisodeSums], Assignment>()
        .request_user_header::<WorkerReport>()
        .max_clients(MAX_WORKERS)
        .max_servers(1)
        .max_nodes(MAX_NODES)
        .max_active_requests_per_client(2)
        .max_response_buffer_size(2)
        .enable_safe_overflow_for_requests(false)
        .enable_safe_overflow_for_responses(false)
        .open_or_create()
        .map_err(|e| anyhow!("cannot open the job service: {e:?}"))
}

/// The event service that wakes the coordinator (`coordinator`) or the workers (`worker`).
pub fn wake_service(node: &Node<Ipc>, whom: &str) -> anyhow::Result<WakeService> {
    node.service_builder(&service_name(&format!("irlab/{whom}-wake"))?)
        .event()
        .max_listeners(MAX_NODES)
        .max_notifiers(MAX_NODES)
        .max_nodes(MAX_NODES)
        .notifier_dead_event(EventId::new(EVENT_NOTIFIER_DEAD))
        .open_or_create()
        .map_err(|e| anyhow!("cannot open the {whom} wake-up service: {e:?}"))
}

/// The service that shares the trainer table with checksum `checksum`.
pub fn trainer_service(node: &Node<Ipc>, checksum: u32) -> anyhow::Result<TrainerService> {
    node.service_builder(&service_name(&format!("irlab/trainer/{checksum:08x}"))?)
        .publish_subscribe::<[f32]>()
        .user_header::<TrainerHeader>()
        .history_size(1)
        .subscriber_max_buffer_size(1)
        .subscriber_max_borrowed_samples(1)
        .max_publishers(1)
        .max_subscribers(MAX_NODES)
        .max_nodes(MAX_NODES)
        .open_or_create()
        .map_err(|e| anyhow!("cannot open the trainer service {checksum:08x}: {e:?}"))
}

/// A notifier that sends `event` on `service`.
pub fn notifier(service: &WakeService, event: usize) -> anyhow::Result<Notifier<Ipc>> {
    service
        .notifier_builder()
        .default_event_id(EventId::new(event))
        .create()
        .map_err(|e| anyhow!("cannot create a notifier: {e:?}"))
}

pub fn listener(service: &WakeService) -> anyhow::Result<Listener<Ipc>> {
    service
        .listener_builder()
        .create()
        .map_err(|e| anyhow!("cannot create a listener: {e:?}"))
}

/// Sleeps on `listener` until a notification arrives or `timeout` passes, taking in the
/// notifications. A timeout below a microsecond reaches the listener's socket as 0, which means
/// no timeout at all — a wait that only a notification ends, not even a signal — so such a
/// timeout only looks.
pub fn sleep_on(listener: &Listener<Ipc>, timeout: Duration) {
    if timeout < Duration::from_micros(1) {
        let _ = listener.try_wait(|_| {});
    } else {
        let _ = listener.timed_wait(|_| {}, timeout);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sleep_with_no_time_left_returns_without_a_notification() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().to_path_buf();
        let (done, slept) = std::sync::mpsc::channel();
        // On a thread of its own, so that a sleep that never ends fails the test.
        std::thread::spawn(move || {
            let scope = Scope::enter(&path).unwrap();
            let node = scope.node("sleeper").unwrap();
            let listener = listener(&wake_service(&node, "test").unwrap()).unwrap();
            for timeout in [
                Duration::ZERO,
                Duration::from_nanos(999),
                Duration::from_millis(20),
            ] {
                let start = std::time::Instant::now();
                sleep_on(&listener, timeout);
                done.send((timeout, start.elapsed())).unwrap();
            }
        });
        // The socket's timeout counts whole kernel ticks from a tick that may be partly gone, so
        // a real timeout can end up to one tick early: 10 ms at the coarsest tick rate (100 Hz).
        let tick = Duration::from_millis(10);
        for _ in 0..3 {
            let (timeout, took) = slept
                .recv_timeout(Duration::from_secs(20))
                .expect("a sleep of at most 20 ms ended");
            assert!(took + tick >= timeout, "{timeout:?}: {took:?}");
        }
    }

    #[test]
    fn cpu_ticks_of_this_process_grow_while_it_works() {
        let pid = std::process::id() as u64;
        let before = process_cpu_ticks(pid).expect("this process has a /proc entry");
        // Ticks are 10 ms; work until one passes, however busy the machine is.
        let start = std::time::Instant::now();
        let mut x = 0u64;
        while process_cpu_ticks(pid).unwrap() == before {
            assert!(
                start.elapsed().as_secs() < 10,
                "no CPU time counted in 10 s"
            );
            for _ in 0..100_000 {
                x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
            }
        }
        assert_eq!(process_cpu_ticks(u32::MAX as u64), None);
    }
}
