//! The transport contract (`empower::transport` module docs), one generic
//! test per case, instantiated for every backend (the iceoryx2 style):
//! ordering, latched late joiners (keep-last 1), large payloads, fan-out,
//! matching, waiting on several inputs at once, a waker, in-place receive,
//! the size limit, backpressure, closing, typed decoding that survives
//! malformed input, the run's isolation filter, and weights read in place
//! through it.
//!
//! Each case gets two transports, as two nodes would: one publishes, the
//! other subscribes.

use empower::msgs::{EvalResult, Message, PolicyWeights};
use empower::transport::local::LocalTransport;
use empower::transport::topics::{Qos, Topic};
use empower::transport::{
    Filter, Publisher, RawPublisher, RawSubscriber, Subscriber, Transport, TransportError,
    MAX_MESSAGE_BYTES,
};
use std::sync::Arc;
use std::time::{Duration, Instant};

const WAIT: Duration = Duration::from_secs(10);

fn topic(ns: &str, name: &str, qos: Qos) -> Topic {
    Topic {
        name: format!("{ns}/{name}"),
        ros_type: EvalResult::ros_type(),
        qos,
    }
}

/// A CDR-shaped payload (encapsulation header + body): what every backend
/// carries. Bodies here are multiples of 4 bytes, since DDS pads to that.
fn cdr(body: &[u8]) -> Vec<u8> {
    let mut v = vec![0, 1, 0, 0];
    v.extend_from_slice(body);
    v
}

/// Keeps the subscriber taking (and dropping) until `done` holds, for at
/// most `WAIT`: messages of different writers have no order among them.
fn settle<M: Message>(sub: &mut Subscriber<M>, done: impl Fn(&Subscriber<M>) -> bool) {
    let t0 = Instant::now();
    while !done(sub) && t0.elapsed() < WAIT {
        let _ = sub.recv_timeout(Duration::from_millis(50)).unwrap();
    }
}

/// Waits until the publisher reaches `n` subscribers (discovery on ros2).
fn matched(p: &mut dyn RawPublisher, n: usize) {
    let t0 = Instant::now();
    while p.matched() < n {
        assert!(
            t0.elapsed() < WAIT,
            "publisher matched {} of {n}",
            p.matched()
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Waits until the subscriber is connected to `n` publishers.
fn connected(s: &mut dyn RawSubscriber, n: usize) {
    let t0 = Instant::now();
    while s.matched() < n {
        assert!(
            t0.elapsed() < WAIT,
            "subscriber matched {} of {n}",
            s.matched()
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Both ends of one subscription matched.
fn pair_matched(p: &mut dyn RawPublisher, s: &mut dyn RawSubscriber) {
    matched(p, 1);
    connected(s, 1);
}

/// A subscriber draining on its own thread.
fn reader(mut sub: Box<dyn RawSubscriber>, n: usize) -> std::thread::JoinHandle<Vec<Vec<u8>>> {
    std::thread::spawn(move || {
        let mut got = Vec::new();
        while got.len() < n {
            match sub.recv_timeout(WAIT).unwrap() {
                Some(m) => got.push(m),
                None => break,
            }
        }
        // Nothing beyond what was sent.
        let extra = sub.recv_timeout(Duration::from_millis(50)).unwrap();
        assert!(
            extra.is_none(),
            "extra message {extra:?} after {}",
            got.len()
        );
        got
    })
}

/// Two nodes' transports of one backend.
type Pair = (Arc<dyn Transport>, Arc<dyn Transport>);

pub fn ordering(t: Pair, ns: &str) {
    let tp = topic(ns, "ordering", Qos::STREAM);
    let mut sub = t.1.subscriber(&tp).unwrap();
    let mut publ = t.0.publisher(&tp).unwrap();
    pair_matched(publ.as_mut(), sub.as_mut());
    let r = reader(sub, 500);
    for i in 0u32..500 {
        publ.publish(&cdr(&i.to_le_bytes())).unwrap();
    }
    let got = r.join().unwrap();
    assert_eq!(got.len(), 500, "every message arrives ({} did)", got.len());
    for (i, m) in got.iter().enumerate() {
        assert_eq!(m, &cdr(&(i as u32).to_le_bytes()), "in order");
    }
}

pub fn latched_late_joiner(t: Pair, ns: &str) {
    let tp = topic(ns, "latched", Qos::LATCHED);
    let mut publ = t.0.publisher(&tp).unwrap();
    let mut early = t.1.subscriber(&tp).unwrap();
    matched(publ.as_mut(), 1);
    for i in 0u8..3 {
        publ.publish(&cdr(&[i; 16])).unwrap();
    }
    // Keep-last 1: a reader that did not keep up sees the newest only.
    let deadline = Instant::now() + WAIT;
    let mut last = None;
    while last != Some(cdr(&[2u8; 16])) && Instant::now() < deadline {
        if let Some(m) = early.recv_timeout(Duration::from_millis(100)).unwrap() {
            last = Some(m);
        }
    }
    assert_eq!(last, Some(cdr(&[2u8; 16])));
    let mut late = t.1.subscriber(&tp).unwrap();
    let m = late
        .recv_timeout(WAIT)
        .unwrap()
        .expect("late joiner gets the last message");
    assert_eq!(m, cdr(&[2u8; 16]), "keep-last 1: only the newest");
    assert!(late
        .recv_timeout(Duration::from_millis(300))
        .unwrap()
        .is_none());
}

pub fn large_payloads(t: Pair, ns: &str) {
    let tp = topic(ns, "large", Qos::STREAM);
    let mut sub = t.1.subscriber(&tp).unwrap();
    let mut publ = t.0.publisher(&tp).unwrap();
    pair_matched(publ.as_mut(), sub.as_mut());
    for (k, size) in [1usize << 10, 5 << 20, 100, 6 << 20]
        .into_iter()
        .enumerate()
    {
        let data = cdr(&(0..size).map(|i| (i * 31 + k) as u8).collect::<Vec<u8>>());
        publ.publish(&data).unwrap();
        let m = sub
            .recv_timeout(WAIT * 2)
            .unwrap()
            .expect("large message arrives");
        assert_eq!(m.len(), size + 4);
        assert!(m == data, "payload of {size} bytes intact");
    }
}

pub fn many_subscribers(t: Pair, ns: &str) {
    let tp = topic(ns, "fanout", Qos::STREAM);
    let mut subs: Vec<_> = (0..5).map(|_| t.1.subscriber(&tp).unwrap()).collect();
    let mut publ = t.0.publisher(&tp).unwrap();
    matched(publ.as_mut(), 5);
    for s in subs.iter_mut() {
        connected(s.as_mut(), 1);
    }
    let readers: Vec<_> = subs.into_iter().map(|s| reader(s, 50)).collect();
    for i in 0u32..50 {
        publ.publish(&cdr(&i.to_le_bytes())).unwrap();
    }
    for r in readers {
        let got = r.join().unwrap();
        let want: Vec<Vec<u8>> = (0u32..50).map(|i| cdr(&i.to_le_bytes())).collect();
        assert_eq!(got, want, "every subscriber gets every message, in order");
    }
}

/// Matching counts both ways, and a publisher with nobody to reach counts 0.
pub fn matching(t: Pair, ns: &str) {
    let tp = topic(ns, "matching", Qos::STREAM);
    let mut publ = t.0.publisher(&tp).unwrap();
    assert_eq!(publ.matched(), 0, "no subscriber yet");
    let mut a = t.1.subscriber(&tp).unwrap();
    let b = t.1.subscriber(&tp).unwrap();
    matched(publ.as_mut(), 2);
    let t0 = Instant::now();
    while a.matched() < 1 {
        assert!(t0.elapsed() < WAIT, "subscriber hears the publisher");
        std::thread::sleep(Duration::from_millis(5));
    }
    drop(b);
    let t0 = Instant::now();
    while publ.matched() > 1 {
        assert!(t0.elapsed() < WAIT * 3, "a dropped subscriber is unmatched");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// `wait` returns when any of the node's subscribers has a message, and
/// when the waker fires; not otherwise.
pub fn wait_on_several_inputs(t: Pair, ns: &str) {
    let (ta, tb) = (
        topic(ns, "wait_a", Qos::STREAM),
        topic(ns, "wait_b", Qos::STREAM),
    );
    let mut sa = t.1.subscriber(&ta).unwrap();
    let mut sb = t.1.subscriber(&tb).unwrap();
    let mut pa = t.0.publisher(&ta).unwrap();
    let mut pb = t.0.publisher(&tb).unwrap();
    pair_matched(pa.as_mut(), sa.as_mut());
    pair_matched(pb.as_mut(), sb.as_mut());
    // Drain anything spurious first (discovery may wake the poll set).
    t.1.wait(Duration::from_millis(50)).unwrap();
    for (p, s, which) in [(&mut pb, &mut sb, "b"), (&mut pa, &mut sa, "a")] {
        let t0 = Instant::now();
        p.publish(&cdr(which.as_bytes().repeat(4).as_slice()))
            .unwrap();
        let deadline = t0 + WAIT;
        let got = loop {
            if let Some(m) = s.try_recv().unwrap() {
                break m;
            }
            assert!(Instant::now() < deadline, "input {which} woke the node");
            t.1.wait(WAIT).unwrap();
        };
        assert_eq!(got, cdr(which.as_bytes().repeat(4).as_slice()));
        assert!(t0.elapsed() < WAIT, "woken by the message, not the timeout");
    }
    // The waker, from another thread.
    let w = t.1.waker();
    let h = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(100));
        w.wake();
    });
    let t0 = Instant::now();
    t.1.wait(Duration::from_secs(30)).unwrap();
    assert!(
        t0.elapsed() < Duration::from_secs(20),
        "the waker ends a wait"
    );
    h.join().unwrap();
    // Nothing pending: a short wait times out empty-handed.
    t.1.wait(Duration::from_millis(10)).unwrap();
    assert!(sa.try_recv().unwrap().is_none() && sb.try_recv().unwrap().is_none());
}

/// In-place receive hands the exact bytes, once.
pub fn receive_in_place(t: Pair, ns: &str) {
    let tp = topic(ns, "in_place", Qos::STREAM);
    let mut sub = t.1.subscriber(&tp).unwrap();
    let mut publ = t.0.publisher(&tp).unwrap();
    pair_matched(publ.as_mut(), sub.as_mut());
    let data = cdr(&[7u8; 4096]);
    publ.publish_with(data.len(), &mut |buf| {
        for (d, s) in buf.iter_mut().zip(&data) {
            d.write(*s);
        }
    })
    .unwrap();
    let deadline = Instant::now() + WAIT;
    let mut seen = None;
    while seen.is_none() {
        assert!(Instant::now() < deadline, "message arrives");
        let got = sub.try_recv_with(&mut |b| seen = Some(b.to_vec())).unwrap();
        if !got {
            t.1.wait(Duration::from_millis(100)).unwrap();
        }
    }
    assert_eq!(seen.unwrap(), data);
    assert!(!sub.try_recv_with(&mut |_| panic!("only once")).unwrap());
}

pub fn too_large(t: Pair, ns: &str) {
    let tp = topic(ns, "too_large", Qos::STREAM);
    let mut publ = t.0.publisher(&tp).unwrap();
    let big = vec![0u8; MAX_MESSAGE_BYTES + 1];
    match publ.publish(&big) {
        Err(TransportError::TooLarge { size, max, .. }) => {
            assert_eq!((size, max), (MAX_MESSAGE_BYTES + 1, MAX_MESSAGE_BYTES));
        }
        r => panic!("expected TooLarge, got {r:?}"),
    }
    let e = publ
        .publish_with(MAX_MESSAGE_BYTES + 1, &mut |_| panic!("not filled"))
        .unwrap_err();
    assert!(matches!(e, TransportError::TooLarge { .. }), "{e}");
}

/// A reader that does not take makes the publisher wait once its queue is
/// full (nothing is dropped), and taking lets it go on; closing the
/// publisher's transport ends such a wait. (Shared-memory and in-process
/// backends: DDS readers acknowledge on receipt, so on ros2 a non-taking
/// reader's cache of `depth` samples is the bound instead; see
/// `ros2_stream_depth`.)
pub fn backpressure(t: Pair, ns: &str) {
    let tp = topic(ns, "backpressure", Qos::STREAM);
    let mut sub = t.1.subscriber(&tp).unwrap();
    let mut publ = t.0.publisher(&tp).unwrap();
    pair_matched(publ.as_mut(), sub.as_mut());
    let n = Qos::STREAM.depth as u32 * 3;
    let (done_tx, done_rx) = std::sync::mpsc::channel();
    let h = std::thread::spawn(move || {
        for i in 0..n {
            publ.publish(&cdr(&i.to_le_bytes())).unwrap();
            done_tx.send(i).unwrap();
        }
        publ
    });
    // The publisher gets about `depth` messages ahead (however slow the
    // machine, it is let get there), then waits: 300 ms later it is no
    // further than before the end.
    let mut ahead = 0u32;
    let t0 = Instant::now();
    while ahead < Qos::STREAM.depth as u32 - 1 && t0.elapsed() < WAIT {
        if done_rx.recv_timeout(Duration::from_millis(50)).is_ok() {
            ahead += 1;
        }
    }
    std::thread::sleep(Duration::from_millis(300));
    ahead += done_rx.try_iter().count() as u32;
    assert!(
        ahead < n && ahead >= Qos::STREAM.depth as u32 - 1,
        "published {ahead} of {n} with nobody reading"
    );
    let mut got = Vec::new();
    while got.len() < n as usize {
        match sub.recv_timeout(WAIT).unwrap() {
            Some(m) => got.push(m),
            None => panic!("stalled after {} messages", got.len()),
        }
    }
    for (i, m) in got.iter().enumerate() {
        assert_eq!(m, &cdr(&(i as u32).to_le_bytes()), "none lost, in order");
    }
    let mut publ = h.join().unwrap();
    // Closing ends a wait for room.
    for i in 0..Qos::STREAM.depth as u32 {
        publ.publish(&cdr(&i.to_le_bytes())).unwrap();
    }
    let t0 = t.0.clone();
    let closer = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(200));
        t0.close();
    });
    let mut r = Ok(());
    for _ in 0..4 {
        r = publ.publish(&cdr(&[9u8; 4]));
        if r.is_err() {
            break;
        }
    }
    closer.join().unwrap();
    // iceoryx2 discards the blocked sample for that subscriber on close
    // (it cannot take back a partly delivered one); the others fail.
    if t.0.name() != "iceoryx2" {
        assert!(matches!(r, Err(TransportError::Closed)), "{r:?}");
    }
    drop(sub);
}

/// A stream subscriber made after another of the same topic in the same
/// transport gets only what is published after it matched, not what the
/// first one received (RustDDS shares one cache per topic and
/// participant).
pub fn a_new_subscriber_starts_now(t: Pair, ns: &str) {
    let tp = topic(ns, "fresh", Qos::STREAM);
    let mut first = t.1.subscriber(&tp).unwrap();
    let mut publ = t.0.publisher(&tp).unwrap();
    pair_matched(publ.as_mut(), first.as_mut());
    for i in 0u32..3 {
        publ.publish(&cdr(&i.to_le_bytes())).unwrap();
    }
    for i in 0u32..3 {
        let m = first
            .recv_timeout(WAIT)
            .unwrap()
            .expect("the first gets all");
        assert_eq!(m, cdr(&i.to_le_bytes()));
    }
    let mut second = t.1.subscriber(&tp).unwrap();
    matched(publ.as_mut(), 2);
    connected(second.as_mut(), 1);
    publ.publish(&cdr(&7u32.to_le_bytes())).unwrap();
    let m = second.recv_timeout(WAIT).unwrap().expect("the new message");
    assert_eq!(m, cdr(&7u32.to_le_bytes()), "only what came after it");
    assert!(second
        .recv_timeout(Duration::from_millis(200))
        .unwrap()
        .is_none());
    drop(first);
}

pub fn typed_messages_and_bad_input(t: Pair, ns: &str) {
    let tp = Topic {
        ros_type: PolicyWeights::ros_type(),
        ..topic(ns, "typed", Qos::STREAM)
    };
    let mut sub = Subscriber::<PolicyWeights>::new(t.1.as_ref(), tp.clone()).unwrap();
    let mut raw = t.0.publisher(&tp).unwrap();
    let mut publ = Publisher::<PolicyWeights>::new(t.0.as_ref(), tp, "run-1", "learner").unwrap();
    matched(raw.as_mut(), 1);
    connected(sub.raw(), 2);
    assert!(sub
        .recv_timeout(Duration::from_millis(10))
        .unwrap()
        .is_none());
    // Garbage, then a truncated message, then a good one.
    raw.publish(&cdr(b"not cdr!")).unwrap();
    let mut good = PolicyWeights {
        data: vec![1.0; 1000],
        ..Default::default()
    };
    let bytes = good.encode();
    raw.publish(&bytes[..bytes.len() / 2]).unwrap();
    publ.publish(&mut good).unwrap();
    let m = sub
        .recv_timeout(WAIT)
        .unwrap()
        .expect("the good message survives");
    // Two writers: the bad messages may arrive after the good one.
    settle(&mut sub, |s| s.dropped.malformed >= 2);
    assert_eq!(m.data, good.data);
    assert_eq!(m.header.run_id, "run-1");
    assert_eq!(m.header.publisher, "learner");
    assert_eq!(m.header.seq, 0);
    assert_eq!(sub.dropped.malformed, 2);
    assert_eq!(publ.published(), 1);
}

/// A subscriber of one run drops (and counts) other runs' messages and
/// those of publishers that may not publish on its topic.
pub fn isolation(t: Pair, ns: &str) {
    let tp = topic(ns, "isolation", Qos::STREAM);
    let mut sub = Subscriber::<EvalResult>::filtered(
        t.1.as_ref(),
        tp.clone(),
        Filter::from("mine", ["evaluator".to_string()]),
    )
    .unwrap();
    let mut other_run =
        Publisher::<EvalResult>::new(t.0.as_ref(), tp.clone(), "theirs", "evaluator").unwrap();
    let mut impostor =
        Publisher::<EvalResult>::new(t.0.as_ref(), tp.clone(), "mine", "env_0").unwrap();
    let mut ours =
        Publisher::<EvalResult>::new(t.0.as_ref(), tp.clone(), "mine", "evaluator").unwrap();
    let mut probe = t.0.publisher(&tp).unwrap();
    matched(probe.as_mut(), 1);
    drop(probe);
    connected(sub.raw(), 3);
    let mut e = EvalResult {
        policy_version: 1,
        ..Default::default()
    };
    other_run.publish(&mut e).unwrap();
    impostor.publish(&mut e).unwrap();
    e.policy_version = 2;
    ours.publish(&mut e).unwrap();
    let m = sub.recv_timeout(WAIT).unwrap().expect("our run's message");
    // Three writers, no order among them: the others may come later.
    settle(&mut sub, |s| s.dropped.total() >= 2);
    assert_eq!(m.policy_version, 2);
    assert_eq!(m.header.run_id, "mine");
    assert_eq!(sub.dropped.other_run, 1);
    assert_eq!(sub.dropped.publisher, 1);
    assert_eq!(sub.received, 1);
}

/// Weights read where they lie through a typed subscriber (what an env
/// worker imports from): the run's filter and malformed input are dropped
/// and counted as for decoded messages, and the view holds the message's
/// head, data and checksum, which checks out.
pub fn weights_in_place(t: Pair, ns: &str) {
    use empower::nn::{Params, Shapes};
    let tp = topic(ns, "weights_in_place", Qos::STREAM);
    let mut sub = Subscriber::<PolicyWeights>::filtered(
        t.1.as_ref(),
        tp.clone(),
        Filter::from("mine", ["learner".to_string()]),
    )
    .unwrap();
    let mk = |run: &str, node: &str| {
        Publisher::<PolicyWeights>::new(t.0.as_ref(), tp.clone(), run, node).unwrap()
    };
    let (mut other_run, mut impostor, mut ours) = (
        mk("theirs", "learner"),
        mk("mine", "env_0"),
        mk("mine", "learner"),
    );
    let mut raw = t.0.publisher(&tp).unwrap();
    matched(raw.as_mut(), 1);
    connected(sub.raw(), 4);
    let params = Params {
        shapes: Shapes(vec![(10, 100)]),
        data: (0..1000).map(|i| i as f32 * 0.25 - 7.0).collect(),
        layout: empower::nn::Layout::Mlp,
    };
    let mut w = PolicyWeights::from_params(&params);
    w.policy_version = 3;
    other_run.publish(&mut w.clone()).unwrap();
    impostor.publish(&mut w.clone()).unwrap();
    raw.publish(&cdr(b"not cdr!")).unwrap();
    ours.publish(&mut w).unwrap();
    let deadline = Instant::now() + WAIT;
    let mut seen = None;
    while seen.is_none() || sub.dropped.total() < 3 {
        assert!(
            Instant::now() < deadline,
            "our weights and the three others arrive"
        );
        let got = sub
            .try_recv_view(|v| {
                let shapes = v.layer_shapes();
                (
                    v.head.clone(),
                    v.data.to_vec(),
                    v.checksum,
                    v.check(&shapes),
                )
            })
            .unwrap();
        match got {
            Some(g) => seen = Some(g),
            None => t.1.wait(Duration::from_millis(100)).unwrap(),
        }
    }
    let (head, data, checksum, check) = seen.unwrap();
    assert_eq!(
        (head.policy_version, head.header.run_id.as_str()),
        (3, "mine")
    );
    assert_eq!(head.header.publisher, "learner");
    assert_eq!(data, params.data);
    assert_eq!(checksum, params.checksum());
    assert_eq!(check, Ok(()));
    assert_eq!(sub.dropped.other_run, 1);
    assert_eq!(sub.dropped.publisher, 1);
    assert_eq!(sub.dropped.malformed, 1);
    assert_eq!(sub.received, 1);
    assert!(sub
        .try_recv_view(|_| panic!("only once"))
        .unwrap()
        .is_none());
}

/// A node hears its own process's publications, as any other's: a stream
/// and a latched topic, published and subscribed on one transport.
pub fn own_process(t: Pair, ns: &str) {
    let tp = topic(ns, "own_stream", Qos::STREAM);
    let mut sub = t.0.subscriber(&tp).unwrap();
    let mut publ = t.0.publisher(&tp).unwrap();
    matched(publ.as_mut(), 1);
    connected(sub.as_mut(), 1);
    for i in 0u32..20 {
        publ.publish(&cdr(&i.to_le_bytes())).unwrap();
    }
    for i in 0u32..20 {
        let m = sub.recv_timeout(WAIT).unwrap().expect("own message");
        assert_eq!(m, cdr(&i.to_le_bytes()));
    }
    let tl = topic(ns, "own_latched", Qos::LATCHED);
    let mut lp = t.0.publisher(&tl).unwrap();
    lp.publish(&cdr(&[5u8; 8])).unwrap();
    let mut late = t.0.subscriber(&tl).unwrap();
    let m = late
        .recv_timeout(WAIT)
        .unwrap()
        .expect("latched own message");
    assert_eq!(m, cdr(&[5u8; 8]));
}

macro_rules! conformance {
    ($backend:ident, $make:expr, [$($case:ident),* $(,)?]) => {
        mod $backend {
            $(
                #[test]
                fn $case() {
                    let ns = format!("/conf_{}_{}_{}", stringify!($backend), stringify!($case), std::process::id());
                    super::$case($make(stringify!($case)), &ns);
                }
            )*
        }
    };
}

fn local(_: &str) -> Pair {
    let bus = LocalTransport::new();
    (Arc::new(bus.handle()), Arc::new(bus.handle()))
}

fn iceoryx2(case: &str) -> Pair {
    use empower::transport::iceoryx2::Iceoryx2Transport;
    let mk = |side: &str| -> Arc<dyn Transport> {
        Arc::new(
            Iceoryx2Transport::new(&format!("conf_{case}_{side}_{}", std::process::id())).unwrap(),
        )
    };
    (mk("pub"), mk("sub"))
}

fn ros2(case: &str) -> Pair {
    use empower::transport::ros2::{Ros2Config, Ros2Transport};
    // One domain per case: the cases run in parallel.
    let domain = 100 + CASES.iter().position(|c| *c == case).unwrap_or(0) as u16;
    let mk = |side: &str| -> Arc<dyn Transport> {
        Arc::new(
            Ros2Transport::new(&Ros2Config {
                domain_id: domain,
                localhost_only: true,
                node_name: format!("conformance_{side}"),
                node_namespace: "/".into(),
                ..Default::default()
            })
            .unwrap(),
        )
    };
    (mk("pub"), mk("sub"))
}

const CASES: &[&str] = &[
    "ordering",
    "latched_late_joiner",
    "large_payloads",
    "many_subscribers",
    "matching",
    "wait_on_several_inputs",
    "receive_in_place",
    "too_large",
    "backpressure",
    "typed_messages_and_bad_input",
    "isolation",
    "weights_in_place",
    "own_process",
    "a_new_subscriber_starts_now",
];

conformance!(
    local,
    super::local,
    [
        ordering,
        latched_late_joiner,
        large_payloads,
        many_subscribers,
        matching,
        wait_on_several_inputs,
        receive_in_place,
        too_large,
        backpressure,
        typed_messages_and_bad_input,
        isolation,
        weights_in_place,
        own_process,
        a_new_subscriber_starts_now,
    ]
);

conformance!(
    iceoryx2,
    super::iceoryx2,
    [
        ordering,
        latched_late_joiner,
        large_payloads,
        many_subscribers,
        matching,
        wait_on_several_inputs,
        receive_in_place,
        too_large,
        backpressure,
        typed_messages_and_bad_input,
        isolation,
        weights_in_place,
        own_process,
        a_new_subscriber_starts_now,
    ]
);

conformance!(
    ros2,
    super::ros2,
    [
        ordering,
        latched_late_joiner,
        large_payloads,
        many_subscribers,
        matching,
        wait_on_several_inputs,
        receive_in_place,
        too_large,
        typed_messages_and_bad_input,
        isolation,
        weights_in_place,
        own_process,
        a_new_subscriber_starts_now,
    ]
);

/// ros2's stream bound: a reader that does not take holds up to its cache
/// depth without loss, however far the writer runs ahead.
#[test]
fn ros2_stream_depth() {
    let t = ros2("backpressure");
    let ns = format!("/conf_ros2_depth_{}", std::process::id());
    let tp = topic(&ns, "depth", Qos::STREAM);
    let mut sub = t.1.subscriber(&tp).unwrap();
    let mut publ = t.0.publisher(&tp).unwrap();
    pair_matched(publ.as_mut(), sub.as_mut());
    for i in 0u32..500 {
        publ.publish(&cdr(&i.to_le_bytes())).unwrap();
    }
    std::thread::sleep(Duration::from_millis(500));
    for i in 0u32..500 {
        let m = sub.recv_timeout(WAIT).unwrap().expect("held in the cache");
        assert_eq!(m, cdr(&i.to_le_bytes()));
    }
}
