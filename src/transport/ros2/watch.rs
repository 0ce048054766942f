//! A way out of a RustDDS deadlock: every call that creates a DDS endpoint
//! is watched, and one that has not returned after [`LIMIT`] calls the
//! process's stall handler (an `empower run` node starts over, see
//! `cli::run`); without a handler nothing is watched.
//!
//! Why: in RustDDS 0.15.1 the discovery thread, announcing a new local
//! endpoint (`Discovery::add_local_writer` / `add_local_reader`), sends one
//! notification per matching endpoint on a 32-slot channel to the
//! participant's event loop *while holding the discovery database's read
//! lock*. With the channel full, it waits for the event loop; the event
//! loop waits for that read lock (`update_participant`), which a thread
//! creating an endpoint has queued for writing behind it (`std`'s RwLock
//! lets a waiting writer go first). None of the three moves again. Seen
//! twice in 566 starts of a six-participant run over three network
//! namespaces, 3 times in 33 on a loaded machine (gdb stacks in
//! `docs/system.md`). Endpoint creation takes milliseconds otherwise, so
//! the limit is far from any honest call.
//!
//! `EMPOWER_STALL=NODE@TOPIC` (a test flag, like `EMPOWER_DROP`) makes
//! node NODE's first creation of a reader of relative topic TOPIC hang
//! as the deadlock does, in a process not yet started over, so that tests
//! can cause what happens by chance.

use std::collections::BTreeMap;
use std::sync::{Mutex, OnceLock};
use std::time::{Duration, Instant};

/// Set in a process that started over, to how many times it did.
pub const RESTARTS_VAR: &str = "EMPOWER_DDS_RESTARTS";

/// How long an endpoint creation may take before it counts as stuck.
pub const LIMIT: Duration = Duration::from_secs(10);

type Handler = Box<dyn Fn(&str) + Send + Sync>;

/// The last id given out, and the calls being watched: since when, what.
type Calls = (u64, BTreeMap<u64, (Instant, String)>);

struct Watch {
    armed: Mutex<Calls>,
    on_stall: Handler,
}

static WATCH: OnceLock<Watch> = OnceLock::new();

/// Installs the stall handler (once per process) and its watching thread.
pub fn install(on_stall: impl Fn(&str) + Send + Sync + 'static) {
    let mut first = false;
    WATCH.get_or_init(|| {
        first = true;
        Watch {
            armed: Mutex::new((0, BTreeMap::new())),
            on_stall: Box::new(on_stall),
        }
    });
    if !first {
        return;
    }
    let spawned = std::thread::Builder::new()
        .name("dds-watch".into())
        .spawn(|| loop {
            std::thread::sleep(Duration::from_millis(500));
            let Some(w) = WATCH.get() else { return };
            let stuck = {
                let a = w.armed.lock().unwrap();
                a.1.values()
                    .find(|(t, _)| t.elapsed() >= LIMIT)
                    .map(|(_, what)| what.clone())
            };
            if let Some(what) = stuck {
                (w.on_stall)(&what);
            }
        });
    if let Err(e) = spawned {
        tracing::warn!("DDS calls not watched: {e}");
    }
}

/// A call being watched; dropping it ends the watch.
pub struct Armed(Option<u64>);

/// Watches the call that follows, named `what` for the handler.
pub fn arm(what: impl FnOnce() -> String) -> Armed {
    let Some(w) = WATCH.get() else {
        return Armed(None);
    };
    let mut a = w.armed.lock().unwrap();
    a.0 += 1;
    let id = a.0;
    a.1.insert(id, (Instant::now(), what()));
    Armed(Some(id))
}

impl Drop for Armed {
    fn drop(&mut self) {
        if let (Some(id), Some(w)) = (self.0, WATCH.get()) {
            w.armed.lock().unwrap().1.remove(&id);
        }
    }
}

/// The variable of the injected stall.
pub const STALL_VAR: &str = "EMPOWER_STALL";

/// Hangs here if `EMPOWER_STALL` names this node (`fqn`, e.g.
/// `/empower/reward`, matched by its last part) and the topic (full
/// name), and the process has not started over yet (`EMPOWER_DDS_RESTARTS`
/// unset). Returns at once otherwise.
pub fn injected_stall(fqn: &str, topic: &str) {
    let Ok(rule) = std::env::var(STALL_VAR) else {
        return;
    };
    if std::env::var_os(RESTARTS_VAR).is_some() {
        return;
    }
    let Some((node, rel)) = rule.split_once('@') else {
        return;
    };
    let node_ok = fqn.rsplit('/').next() == Some(node);
    if node_ok && crate::transport::faults::is_topic(topic, rel) {
        tracing::warn!("{fqn}: {topic}: stalled on purpose ({STALL_VAR})");
        loop {
            std::thread::park();
        }
    }
}
