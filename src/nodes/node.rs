//! What every node is to the runtime: it opens its ports, names the streams
//! that must reach their subscribers before step 0, and serves until the
//! run's end is drained. [`run`] does the rest, once for every node: it
//! starts the runtime (status, heartbeat, services, peers; under
//! `lifecycle: managed` the wait for `configure`), waits for the streams,
//! announces `ready` (under `managed`, the wait for `activate`), and
//! concludes (`finished` or `failed`, the wait to be released).

use super::runtime::Runtime;
use super::{NodeCtx, NodeKind};
use anyhow::Result;

/// A stream a node publishes: its subscribers matched so far, and how many
/// it needs before step 0 (a stream message sent before is lost on
/// discovery-based transports).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Stream {
    pub label: &'static str,
    pub matched: usize,
    pub expected: usize,
}

/// A node of the run, as the runtime drives it.
pub trait Node<'a>: Sized {
    const KIND: NodeKind;

    /// Opens the node's ports and does its setup (maps, agents, files).
    fn open(ctx: &'a NodeCtx, rt: &mut Runtime) -> Result<Self>;

    /// Its streams, matched so far (asked again until each has its
    /// subscribers; none: ready once open).
    fn streams(&mut self) -> Vec<Stream> {
        Vec::new()
    }

    /// Its work, from `ready` until the run's end is drained (`Ok` also
    /// when the node was stopped).
    fn serve(self, rt: &mut Runtime) -> Result<()>;
}

/// Runs node `N` from its start to its end.
pub fn run<'a, N: Node<'a>>(ctx: &'a NodeCtx) -> Result<()> {
    let mut rt = Runtime::start(ctx, N::KIND)?;
    let r = up::<N>(ctx, &mut rt).and_then(|n| n.serve(&mut rt));
    rt.conclude(ctx, r)
}

/// Opened, its streams matched, ready (and, if managed, activated).
fn up<'a, N: Node<'a>>(ctx: &'a NodeCtx, rt: &mut Runtime) -> Result<N> {
    let mut n = N::open(ctx, rt)?;
    rt.await_streams(&mut || n.streams())?;
    rt.ready()?;
    Ok(n)
}
