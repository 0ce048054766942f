//! The node runtime: one event loop per node over its transport, and the
//! run's lifecycle on the wire.
//!
//! * **Event loop.** [`Runtime::wait`] blocks on every input of the node at
//!   once (the transport's poll set), a deadline the node chooses, and its
//!   stop signal; after each return the node looks at its subscribers.
//!   Nothing sleeps to coordinate. The compute (rollouts, updates,
//!   evaluations) runs synchronously on the node's thread, between waits.
//! * **Lifecycle.** Every node announces its state — `starting`, `ready`,
//!   `running`, `finished`, `failed` (with the reason) — on `/diagnostics`
//!   as `diagnostic_msgs/DiagnosticArray`, at once on every change and every
//!   [`HEARTBEAT`] from a thread of its own (so a long computation does not
//!   look like a dead node). The status carries the run id, namespace, node
//!   kind, an incarnation (pid and start time: a respawned node is a new
//!   incarnation), what it has published per topic, and what it dropped.
//!   Each state is also a managed-node lifecycle state (served over ros2);
//!   under `lifecycle: managed` a node is held `unconfigured` until a
//!   lifecycle client's `configure`, and `inactive` until its `activate`
//!   ([`Runtime::ready`]).
//! * **Peers.** Each node reads the others' statuses of the same run and
//!   namespace: who is ready, who finished, who restarted, who went silent
//!   for [`PEER_TIMEOUT`].
//!
//! The run's protocol on top (SPEC §2.6): step 0 waits until every node of
//! the run's graph is ready with its stream publishers matched; the learner
//! announces the end (`done` on the policy topic); each node drains what it
//! holds and reports `finished` with its final publication counts; once all
//! have, the learner reports `finished` too. Under a launcher
//! (`supervised`) nodes then wait to be stopped; alone, a node exits once
//! the learner finished (or went silent).

use super::node::Stream;
use super::params::LifecycleMode;
pub use super::status::{Awaiting, NodeState, RunKey, RunStatus};
use super::{NodeCtx, NodeKind};
use crate::msgs::DiagnosticArray;
use crate::transport::topics::Topics;
use crate::transport::{LifecycleCell, Publisher, Subscriber, TransportError};
use anyhow::Result;
use std::collections::BTreeMap;
use std::sync::atomic::Ordering;
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// How long a node waits, after its last stream message, for every
/// subscriber to acknowledge it, before it announces its final counts.
pub const FINAL_FLUSH: Duration = Duration::from_secs(3);
/// How long a drain waits for messages that were announced (in a peer's
/// final counts) but have not arrived: a reliable transport repairs a lost
/// message within a fraction of a second, so past this it is gone, and the
/// node ends naming it instead of hanging the run.
pub const DRAIN_GRACE: Duration = Duration::from_secs(10);

/// Where a node's end-of-run drain stands.
pub enum Drain {
    /// Everything announced has arrived.
    Done,
    /// Some final count is still unknown, or the grace is still running.
    Waiting,
    /// Announced but not arrived within [`DRAIN_GRACE`]: these.
    GaveUp(Vec<String>),
}

/// The clock of a drain's grace.
#[derive(Default)]
pub struct DrainGrace {
    short_since: Option<Instant>,
}

/// What a drain has learnt so far: whether every peer it drains has
/// announced its final counts, and what is announced but not arrived.
pub struct Shortfall {
    pub all_final: bool,
    pub missing: Vec<String>,
}

impl DrainGrace {
    /// The grace runs from the first moment something announced is
    /// missing, also while other peers have yet to announce (so that the
    /// drains of a chain of nodes wait out one grace, not one each).
    pub fn check(&mut self, s: Shortfall) -> Drain {
        if s.missing.is_empty() {
            self.short_since = None;
            return if s.all_final {
                Drain::Done
            } else {
                Drain::Waiting
            };
        }
        let since = self.short_since.get_or_insert_with(Instant::now);
        if s.all_final && since.elapsed() > DRAIN_GRACE {
            Drain::GaveUp(s.missing)
        } else {
            Drain::Waiting
        }
    }
}
/// How often a node repeats its status.
pub const HEARTBEAT: Duration = Duration::from_millis(1000);
/// A peer not heard from for this long is considered gone.
pub const PEER_TIMEOUT: Duration = Duration::from_millis(3500);
/// While a node waits for its publishers to be matched.
const MATCH_RECHECK: Duration = Duration::from_millis(10);

/// What the heartbeat thread publishes.
#[derive(Debug)]
struct Shared {
    status: RunStatus,
    /// Bumped on every change, so the heartbeat thread publishes at once.
    version: u64,
    exit: bool,
}

/// A peer's last status.
#[derive(Debug, Clone)]
pub struct Peer {
    pub status: RunStatus,
    pub last_seen: Instant,
}

/// Something that changed about a peer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PeerEvent {
    /// First heard of, or changed state.
    State(String, NodeState),
    /// A new incarnation (the node was restarted).
    Restarted(String),
}

fn hostname() -> String {
    let mut buf = [0u8; 256];
    // SAFETY: gethostname writes at most buf.len() bytes into buf.
    let r = unsafe { libc::gethostname(buf.as_mut_ptr().cast(), buf.len()) };
    if r != 0 {
        return String::new();
    }
    let n = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
    String::from_utf8_lossy(&buf[..n]).into_owned()
}

/// The thread that publishes the node's status: at once on every change,
/// and every [`HEARTBEAT`] (so a long computation does not look like a
/// dead node), until the status says `exit`.
fn spawn_heartbeat(
    sh: SharedStatus,
    mut publ: Publisher<DiagnosticArray>,
    node: &str,
) -> std::io::Result<std::thread::JoinHandle<()>> {
    let node = node.to_string();
    std::thread::Builder::new()
        .name(format!("{node}-heartbeat"))
        .spawn(move || {
            let (lock, cv) = &*sh;
            let Ok(mut st) = lock.lock() else { return };
            loop {
                let mut msg = DiagnosticArray {
                    status: vec![st.status.to_msg()],
                    ..Default::default()
                };
                let seen = st.version;
                let exit = st.exit;
                drop(st);
                if let Err(e) = publ.publish(&mut msg) {
                    if !matches!(e, TransportError::Closed) {
                        tracing::warn!("{node}: /diagnostics: {e}");
                    }
                }
                if exit {
                    return;
                }
                let Ok(g) = lock.lock() else { return };
                // A timer, not coordination: wakes on any change.
                let Ok((g, _)) =
                    cv.wait_timeout_while(g, HEARTBEAT, |s| s.version == seen && !s.exit)
                else {
                    return;
                };
                st = g;
            }
        })
}

/// The heartbeat thread's shared state.
type SharedStatus = Arc<(Mutex<Shared>, Condvar)>;

/// A node's side of the lifecycle: its status (published by a heartbeat
/// thread), its peers, its event loop.
pub struct Runtime {
    pub name: String,
    pub kind: NodeKind,
    pub key: RunKey,
    shared: SharedStatus,
    heartbeat: Option<std::thread::JoinHandle<()>>,
    diag: Subscriber<DiagnosticArray>,
    pub peers: BTreeMap<String, Peer>,
    transport: Arc<dyn crate::transport::Transport>,
    stop: Arc<std::sync::atomic::AtomicBool>,
    started: Instant,
    /// The managed-node lifecycle state the node's state stands for
    /// (served over ros2).
    lifecycle: Arc<LifecycleCell>,
    /// Whether a lifecycle client may pause the node.
    pausable: bool,
    /// `lifecycle: managed`: an outside manager configures and activates
    /// the node.
    managed: bool,
    /// What the peers did while the node was held (see [`Runtime::hold`]),
    /// for its next [`Runtime::poll_peers`].
    held_events: Vec<PeerEvent>,
}

impl Runtime {
    /// Starts announcing `starting` and listening to the run's peers.
    pub fn start(ctx: &NodeCtx, kind: NodeKind) -> Result<Runtime> {
        let run = &ctx.params.run;
        let topics = ctx.topics();
        let key = RunKey {
            run_id: run.run_id.clone(),
            namespace: topics.namespace.clone(),
        };
        let t = ctx.transport.clone();
        // `ros2 param list/get` and `ros2 lifecycle get` on the node (ros2;
        // the others have no services: the status shows the state).
        t.serve_parameters(crate::nodes::params::ros_parameters(&ctx.params))?;
        let managed = run.lifecycle == LifecycleMode::Managed;
        let mut status = RunStatus::starting(key.clone(), &ctx.name, kind, String::new());
        // Managed: held `unconfigured` until a manager's `configure`.
        status.paused = managed;
        let lifecycle = Arc::new(LifecycleCell::default());
        lifecycle.set(status.lifecycle());
        t.serve_lifecycle(lifecycle.clone())?;
        let diag = Subscriber::<DiagnosticArray>::new(t.as_ref(), Topics::diagnostics())?;
        let publ = Publisher::<DiagnosticArray>::new(
            t.as_ref(),
            Topics::diagnostics(),
            &run.run_id,
            &ctx.name,
        )?;
        let incarnation = format!(
            "{}-{}",
            std::process::id(),
            SystemTime::now()
                .duration_since(UNIX_EPOCH)
                .map_or(0, |d| d.as_nanos())
        );
        status.incarnation = incarnation;
        status.hostname = hostname();
        let shared: SharedStatus = Arc::new((
            Mutex::new(Shared {
                status,
                version: 0,
                exit: false,
            }),
            Condvar::new(),
        ));
        let heartbeat = spawn_heartbeat(shared.clone(), publ, &ctx.name)?;
        let mut rt = Runtime {
            name: ctx.name.clone(),
            kind,
            key,
            shared,
            heartbeat: Some(heartbeat),
            diag,
            peers: BTreeMap::new(),
            transport: t,
            stop: ctx.stop.clone(),
            started: Instant::now(),
            lifecycle,
            pausable: false,
            managed,
            held_events: Vec::new(),
        };
        rt.hold()?;
        Ok(rt)
    }

    /// Announces `ready` (its ports open, its subscribers matched). Under
    /// `lifecycle: managed` the node then waits, `inactive`, for a
    /// manager's `activate`, and is `running` (`active`) from there.
    pub(super) fn ready(&mut self) -> Result<()> {
        self.set_state(NodeState::Ready, "");
        if self.managed {
            self.hold()?;
            if !self.stopped() {
                self.set_state(NodeState::Running, "");
            }
        }
        Ok(())
    }

    /// Under `lifecycle: managed`: holds the node where it is
    /// (`unconfigured` while starting, `inactive` when ready) until a
    /// lifecycle client asks for the next transition or the node is
    /// stopped. Peers are read meanwhile (their silence is noticed as
    /// always) and what they did is kept for the node's next wait.
    fn hold(&mut self) -> Result<()> {
        if !self.managed {
            return Ok(());
        }
        let lifecycle = self.set_paused(true);
        tracing::info!(
            "{}: {} until a lifecycle manager asks it to {}",
            self.name,
            crate::msgs::lifecycle::state::label(lifecycle),
            if lifecycle == crate::msgs::lifecycle::state::UNCONFIGURED {
                "configure"
            } else {
                "activate"
            }
        );
        while self.paused() && !self.stopped() {
            self.transport.wait(HEARTBEAT)?;
            let events = self.read_peers()?;
            self.held_events.extend(events);
        }
        Ok(())
    }

    fn update(&self, f: impl FnOnce(&mut Shared)) {
        let (lock, cv) = &*self.shared;
        if let Ok(mut st) = lock.lock() {
            f(&mut st);
            st.version += 1;
            cv.notify_all();
        }
    }

    /// Changes the node's status; published at once if it changed (a node
    /// may set a value on every turn of its loop, and its own status wakes
    /// that loop, so an unchanged one is not sent again).
    pub fn set(&self, f: impl FnOnce(&mut RunStatus)) {
        let (lock, cv) = &*self.shared;
        if let Ok(mut st) = lock.lock() {
            let before = st.status.clone();
            f(&mut st.status);
            if st.status != before {
                st.version += 1;
                cv.notify_all();
            }
        }
    }

    /// Announces a new state (and reason).
    pub fn set_state(&self, state: NodeState, reason: impl Into<String>) {
        let reason = reason.into();
        let mut lifecycle = state.lifecycle();
        self.update(|s| {
            s.status.state = state;
            s.status.reason = reason;
            lifecycle = s.status.lifecycle();
        });
        self.lifecycle.set(lifecycle);
    }

    /// The node may be paused from outside while it runs (a lifecycle
    /// client's `deactivate`, then `activate` to resume; over ros2).
    pub fn pausable(&mut self) {
        self.pausable = true;
        self.accept_transitions();
    }

    /// Whether a lifecycle client paused the node.
    pub fn paused(&self) -> bool {
        self.shared.0.lock().is_ok_and(|s| s.status.paused)
    }

    /// The transitions a lifecycle client may ask for now: the next step
    /// of a managed node held on its way up, or a pausable node's pause
    /// and resume.
    fn accept_transitions(&self) {
        use crate::msgs::lifecycle::{state, transition};
        let held = self.paused() && self.state() < NodeState::Running;
        let accepts = if held && self.state() == NodeState::Starting {
            vec![(transition::CONFIGURE, state::UNCONFIGURED)]
        } else if held || (self.pausable && self.paused()) {
            vec![(transition::ACTIVATE, state::INACTIVE)]
        } else if self.pausable {
            vec![(transition::DEACTIVATE, state::ACTIVE)]
        } else {
            vec![]
        };
        self.lifecycle.accept(accepts, self.transport.waker());
    }

    /// Takes the transitions a lifecycle client asked for.
    fn take_lifecycle_requests(&mut self) {
        use crate::msgs::lifecycle::transition;
        for t in self.lifecycle.take_requests() {
            // `deactivate` pauses; `configure` and `activate` let the node
            // go on.
            let pause = t == transition::DEACTIVATE;
            tracing::info!(
                "{}: {} by a lifecycle client",
                self.name,
                transition::label(t)
            );
            self.set_paused(pause);
        }
    }

    /// Pauses (or holds) the node or lets it go on: its status, its
    /// managed-node state (returned) and the transitions it takes next.
    fn set_paused(&self, paused: bool) -> u8 {
        let mut lifecycle = 0;
        self.update(|s| {
            s.status.paused = paused;
            lifecycle = s.status.lifecycle();
        });
        self.lifecycle.set(lifecycle);
        self.accept_transitions();
        lifecycle
    }

    pub fn state(&self) -> NodeState {
        self.shared
            .0
            .lock()
            .map_or(NodeState::Failed, |s| s.status.state)
    }

    /// The end of a node's output: `out` flushed (its subscribers'
    /// acknowledgements awaited, at most [`FINAL_FLUSH`]), then its final
    /// count announced together with `also`'s (streams that need no
    /// flush; topics by relative name, e.g. `transitions/raw`), in one
    /// status, so that no peer drains on part of them.
    pub fn end_stream<M: crate::msgs::Message>(
        &self,
        label: &str,
        out: &mut crate::transport::typed::Publisher<M>,
        also: &[(&str, u64)],
    ) {
        self.flushed(label, out.flush(FINAL_FLUSH));
        let n = out.published();
        self.update(|s| {
            for (t, n) in std::iter::once((label, n)).chain(also.iter().copied()) {
                s.status.published.insert(t.to_string(), n);
            }
            s.status.final_counts = true;
        });
    }

    /// Logs a final flush that did not complete (see
    /// [`crate::transport::RawPublisher::flush`]): a subscriber that did not
    /// acknowledge in [`FINAL_FLUSH`] is dead or unreachable, and its
    /// drain will rely on the node's lifecycle instead.
    fn flushed(&self, topic: &str, r: Result<bool, TransportError>) {
        match r {
            Ok(true) => {}
            Ok(false) => tracing::info!(
                "{}: {topic}: not every subscriber acknowledged within {:?}",
                self.name,
                FINAL_FLUSH
            ),
            Err(e) => tracing::warn!("{}: {topic}: flush: {e}", self.name),
        }
    }

    /// Records dropped input on `topic`.
    pub fn dropped(&self, topic: &str, n: u64) {
        self.set(|s| {
            if s.dropped.get(topic).copied().unwrap_or(0) != n {
                s.dropped.insert(topic.to_string(), n);
            }
        });
    }

    /// Whether the node was asked to stop (signal, launcher, test).
    pub fn stopped(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }

    /// Seconds since the node started (log lines).
    pub fn elapsed(&self) -> f64 {
        self.started.elapsed().as_secs_f64()
    }

    /// Waits for any input, the stop signal, or `until` (at most a
    /// heartbeat, so that peers' silence is noticed); then reads the peers'
    /// statuses and returns what changed about them.
    pub fn wait(&mut self, until: Option<Instant>) -> Result<Vec<PeerEvent>> {
        if !self.stopped() {
            let cap = Instant::now() + HEARTBEAT;
            let until = until.map_or(cap, |u| u.min(cap));
            let left = until.saturating_duration_since(Instant::now());
            if !left.is_zero() {
                self.transport.wait(left)?;
            }
        }
        self.poll_peers()
    }

    /// Takes what a lifecycle client asked for, and reads the peers'
    /// statuses that arrived (without waiting).
    pub fn poll_peers(&mut self) -> Result<Vec<PeerEvent>> {
        let mut events = std::mem::take(&mut self.held_events);
        events.extend(self.read_peers()?);
        Ok(events)
    }

    fn read_peers(&mut self) -> Result<Vec<PeerEvent>> {
        self.take_lifecycle_requests();
        let mut events = Vec::new();
        while let Some(a) = self.diag.try_recv()? {
            for s in a.status.iter().filter(|s| self.key.owns(s)) {
                let status = match RunStatus::from_msg(s) {
                    Ok(st) if st.node != self.name => st,
                    Ok(_) => continue,
                    Err(e) => {
                        tracing::debug!("{}: a status of {}: {e}", self.name, s.name);
                        continue;
                    }
                };
                let (name, state) = (status.node.clone(), status.state);
                let inc = status.incarnation.clone();
                let peer = Peer {
                    status,
                    last_seen: Instant::now(),
                };
                match self.peers.insert(name.clone(), peer) {
                    None => {
                        tracing::debug!("{}: peer {name} is {}", self.name, state.as_str());
                        events.push(PeerEvent::State(name, state))
                    }
                    Some(old) if old.status.incarnation != inc => {
                        tracing::info!("{}: peer {name} restarted ({})", self.name, state.as_str());
                        events.push(PeerEvent::Restarted(name.clone()));
                        events.push(PeerEvent::State(name, state));
                    }
                    Some(old) if old.status.state != state => {
                        events.push(PeerEvent::State(name, state));
                    }
                    Some(_) => {}
                }
            }
        }
        Ok(events)
    }

    /// A peer heard from within [`PEER_TIMEOUT`], in a state at or past `s`.
    pub fn peer_is(&self, name: &str, s: NodeState) -> bool {
        self.peers.get(name).is_some_and(|p| {
            p.last_seen.elapsed() < PEER_TIMEOUT
                && p.status.state >= s
                && p.status.state != NodeState::Failed
        })
    }

    /// A peer that has not been heard from for [`PEER_TIMEOUT`] (or never).
    pub fn peer_lost(&self, name: &str) -> bool {
        self.peers
            .get(name)
            .is_none_or(|p| p.last_seen.elapsed() >= PEER_TIMEOUT)
    }

    /// Waits until each of a node's streams (asked again on every turn)
    /// reaches its expected number of subscribers.
    pub fn await_streams(&mut self, streams: &mut dyn FnMut() -> Vec<Stream>) -> Result<()> {
        let t0 = Instant::now();
        let mut logged = false;
        loop {
            let missing: Vec<String> = streams()
                .iter()
                .filter(|s| s.matched < s.expected)
                .map(|s| format!("{} ({} of {} subscribers)", s.label, s.matched, s.expected))
                .collect();
            if missing.is_empty() {
                return Ok(());
            }
            if self.stopped() {
                anyhow::bail!("stopped while matching {}", missing.join(", "));
            }
            if !logged && t0.elapsed() > Duration::from_secs(10) {
                tracing::info!("{}: still matching {}", self.name, missing.join(", "));
                logged = true;
            }
            // Matches come from DDS discovery, which does not wake the
            // poll set: look again shortly (only while starting).
            self.wait(Some(Instant::now() + MATCH_RECHECK))?;
        }
    }

    /// Ends a node's run: on success it reports `finished` and waits to be
    /// released (see the module docs); on an error it reports `failed` with
    /// the reason and returns the error.
    pub fn conclude(&mut self, ctx: &NodeCtx, r: Result<()>) -> Result<()> {
        match r {
            Ok(()) => {
                if !self.stopped() {
                    self.set_state(NodeState::Finished, "");
                    self.await_release(ctx)?;
                }
                self.shutdown();
                Ok(())
            }
            // Asked to stop while waiting: not a failure of this node.
            Err(e) if self.stopped() => {
                tracing::info!("{}: stopped ({e:#})", self.name);
                self.shutdown();
                Ok(())
            }
            Err(e) => {
                self.set_state(NodeState::Failed, format!("{e:#}"));
                self.shutdown();
                Err(e)
            }
        }
    }

    /// A finished node's last wait: supervised, until stopped; alone, until
    /// the learner finished (the learner: until the others are gone).
    fn await_release(&mut self, ctx: &NodeCtx) -> Result<()> {
        let supervised = ctx.params.run.supervised;
        loop {
            if self.stopped() {
                return Ok(());
            }
            if !supervised {
                let learners: Vec<&String> = self
                    .peers
                    .iter()
                    .filter(|(_, p)| p.status.kind == NodeKind::Learner)
                    .map(|(n, _)| n)
                    .collect();
                let released = if self.kind == NodeKind::Learner {
                    self.peers.keys().all(|n| self.peer_lost(n))
                } else {
                    learners
                        .iter()
                        .all(|n| self.peer_is(n, NodeState::Finished) || self.peer_lost(n))
                };
                if released {
                    return Ok(());
                }
            }
            self.wait(None)?;
        }
    }

    /// Ends the heartbeat with a last status.
    pub fn shutdown(&mut self) {
        self.lifecycle.set(crate::msgs::lifecycle::state::FINALIZED);
        self.update(|s| s.exit = true);
        if let Some(h) = self.heartbeat.take() {
            let _ = h.join();
        }
    }
}

impl Drop for Runtime {
    fn drop(&mut self) {
        self.shutdown();
    }
}
