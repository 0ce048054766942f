//! One conformance suite, generic over the transport trait, run against
//! every backend: ordering, latched late joiners, large payloads, many
//! subscribers, and typed decoding that survives malformed messages.

use empower::msgs::{EvalResult, Message, PolicyWeights};
use empower::transport::local::LocalTransport;
use empower::transport::topics::{Qos, Topic};
use empower::transport::{Publisher, Subscriber, Transport};
use std::time::Duration;

const WAIT: Duration = Duration::from_secs(5);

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

/// Gives discovery-based backends time to match endpoints.
fn settle(t: &dyn Transport) {
    if t.name() == "ros2" {
        std::thread::sleep(Duration::from_millis(1500));
    }
}

/// A subscriber draining on its own thread (reliable backends may make a
/// publisher wait for a slow reader, as a real pipeline would).
fn reader(
    mut sub: Box<dyn empower::transport::RawSubscriber>,
    n: usize,
) -> std::thread::JoinHandle<Vec<Vec<u8>>> {
    // Connect before the publisher starts (iceoryx2 connects on receive).
    let _ = sub.recv_timeout(Duration::from_millis(10));
    std::thread::spawn(move || {
        let mut got = Vec::new();
        while got.len() < n {
            match sub.recv_timeout(WAIT).unwrap() {
                Some(m) => got.push(m),
                None => break,
            }
        }
        // Nothing beyond what was sent.
        assert!(sub
            .recv_timeout(Duration::from_millis(50))
            .unwrap()
            .is_none());
        got
    })
}

pub fn ordering(t: &dyn Transport, ns: &str) {
    let tp = topic(ns, "ordering", Qos::STREAM);
    let sub = t.subscriber(&tp).unwrap();
    let mut publ = t.publisher(&tp).unwrap();
    settle(t);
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

pub fn latched_late_joiner(t: &dyn Transport, ns: &str) {
    let tp = topic(ns, "latched", Qos::LATCHED);
    let mut publ = t.publisher(&tp).unwrap();
    // An early subscriber keeps the topic alive on backends that need one.
    let _early = t.subscriber(&tp).unwrap();
    settle(t);
    for i in 0u8..3 {
        publ.publish(&cdr(&[i; 16])).unwrap();
    }
    std::thread::sleep(Duration::from_millis(100));
    let mut late = t.subscriber(&tp).unwrap();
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

pub fn large_payloads(t: &dyn Transport, ns: &str) {
    let tp = topic(ns, "large", Qos::STREAM);
    let mut sub = t.subscriber(&tp).unwrap();
    let mut publ = t.publisher(&tp).unwrap();
    settle(t);
    let _ = sub.recv_timeout(Duration::from_millis(10));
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

pub fn many_subscribers(t: &dyn Transport, ns: &str) {
    let tp = topic(ns, "fanout", Qos::STREAM);
    let subs: Vec<_> = (0..5).map(|_| t.subscriber(&tp).unwrap()).collect();
    let mut publ = t.publisher(&tp).unwrap();
    settle(t);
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

pub fn typed_messages_and_bad_input(t: &dyn Transport, ns: &str) {
    let tp = Topic {
        ros_type: PolicyWeights::ros_type(),
        ..topic(ns, "typed", Qos::STREAM)
    };
    let mut sub = Subscriber::<PolicyWeights>::new(t, tp.clone()).unwrap();
    let mut raw = t.publisher(&tp).unwrap();
    let mut publ = Publisher::<PolicyWeights>::new(t, tp, "run-1", "learner").unwrap();
    settle(t);
    assert!(sub
        .recv_timeout(Duration::from_millis(10))
        .unwrap()
        .is_none());
    // Garbage, then a truncated message, then a good one.
    raw.publish(b"not cdr").unwrap();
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
    assert_eq!(m.data, good.data);
    assert_eq!(m.header.run_id, "run-1");
    assert_eq!(m.header.publisher, "learner");
    assert_eq!(m.header.seq, 0);
    assert_eq!(sub.rejected, 2);
}

fn suite(t: &dyn Transport, ns: &str) {
    ordering(t, ns);
    latched_late_joiner(t, ns);
    large_payloads(t, ns);
    many_subscribers(t, ns);
    typed_messages_and_bad_input(t, ns);
}

#[test]
fn local_transport_conforms() {
    suite(&LocalTransport::new(), "/test_local");
}

#[test]
fn iceoryx2_transport_conforms() {
    use empower::transport::iceoryx2::Iceoryx2Transport;
    let t = Iceoryx2Transport::new(&format!("conformance_{}", std::process::id())).unwrap();
    suite(&t, &format!("/test_iox_{}", std::process::id()));
}

#[test]
fn ros2_transport_conforms_on_localhost() {
    use empower::transport::ros2::{Ros2Config, Ros2Transport};
    let t = Ros2Transport::new(&Ros2Config {
        domain_id: 77,
        localhost_only: true,
        node_name: "conformance".into(),
        node_namespace: "/".into(),
    })
    .unwrap();
    suite(&t, "/test_ros2");
}
