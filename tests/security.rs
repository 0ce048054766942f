//! `empower security`: a keystore and an enclave in SROS2's layout, checked
//! with the `openssl` tool (chain, subject, S/MIME signatures of both
//! documents against the permissions CA), and what it refuses.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn empower(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_empower"))
        .args(args)
        .env_remove("ROS_DOMAIN_ID")
        .output()
        .unwrap()
}

fn openssl(args: &[&str]) -> Output {
    Command::new("openssl").args(args).output().unwrap()
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn fresh(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("empower_security_{name}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// The document a detached S/MIME signature covers, verified against `ca`
/// (line ends as signed: S/MIME text is CRLF).
fn signed_text(p7s: &Path, ca: &Path) -> String {
    let o = openssl(&["smime", "-verify", "-text", "-in", p(p7s), "-CAfile", p(ca)]);
    assert!(o.status.success(), "{}", text(&o));
    String::from_utf8_lossy(&o.stdout).replace("\r\n", "\n")
}

fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

/// Whether the `openssl` tool is here (it says so when not: skipped).
fn have_openssl() -> bool {
    let ok = Command::new("openssl").arg("version").output().is_ok();
    if !ok {
        eprintln!("skipped: no openssl");
    }
    ok
}

fn mode(path: &Path) -> u32 {
    use std::os::unix::fs::PermissionsExt;
    std::fs::metadata(path).unwrap().permissions().mode() & 0o777
}

#[test]
fn a_keystore_and_an_enclave_check_out_with_openssl() {
    if !have_openssl() {
        return;
    }
    let ks = fresh("ks");
    let o = empower(&["security", "create-keystore", p(&ks), "--domain-id", "7"]);
    assert!(o.status.success(), "{}", text(&o));
    let o = empower(&[
        "security",
        "create-enclave",
        p(&ks),
        "/empower/evaluator",
        "--domain-id",
        "7",
        "--publish",
        "rt/empower/eval",
        "--subscribe",
        "rt/empower/policy,rt/empower/grid_map",
    ]);
    assert!(o.status.success(), "{}", text(&o));

    // SROS2's file names, the shared files linked where it links them.
    let e = ks.join("enclaves/empower/evaluator");
    for f in [
        "public/ca.cert.pem",
        "public/identity_ca.cert.pem",
        "public/permissions_ca.cert.pem",
        "private/ca.key.pem",
        "private/identity_ca.key.pem",
        "private/permissions_ca.key.pem",
        "enclaves/governance.xml",
        "enclaves/governance.p7s",
    ] {
        assert!(ks.join(f).is_file(), "{f}");
    }
    for f in [
        "cert.pem",
        "key.pem",
        "permissions.xml",
        "permissions.p7s",
        "governance.p7s",
        "identity_ca.cert.pem",
        "permissions_ca.cert.pem",
    ] {
        assert!(e.join(f).is_file(), "enclave file {f}");
    }
    assert_eq!(mode(&ks.join("private/ca.key.pem")), 0o600);
    assert_eq!(mode(&e.join("key.pem")), 0o600);

    // The enclave's certificate: issued by the CA, subject its name.
    let ca = ks.join("public/ca.cert.pem");
    let o = openssl(&["verify", "-CAfile", p(&ca), p(&e.join("cert.pem"))]);
    assert!(o.status.success(), "{}", text(&o));
    let o = openssl(&["x509", "-noout", "-subject", "-in", p(&e.join("cert.pem"))]);
    assert!(text(&o).contains("CN = /empower/evaluator"), "{}", text(&o));
    let o = openssl(&["pkey", "-noout", "-text", "-in", p(&e.join("key.pem"))]);
    assert!(text(&o).contains("prime256v1"), "{}", text(&o));

    // Both documents signed by the permissions CA, and saying what was asked.
    let perm_ca = e.join("permissions_ca.cert.pem");
    let gov = signed_text(&e.join("governance.p7s"), &perm_ca);
    assert_eq!(
        gov,
        std::fs::read_to_string(ks.join("enclaves/governance.xml")).unwrap()
    );
    assert!(gov.contains("<id>7</id>"));
    assert!(gov.contains("<allow_unauthenticated_participants>false"));
    assert!(gov.contains("<data_protection_kind>ENCRYPT"));
    let perm = signed_text(&e.join("permissions.p7s"), &perm_ca);
    assert_eq!(
        perm,
        std::fs::read_to_string(e.join("permissions.xml")).unwrap()
    );
    assert!(perm.contains("<subject_name>CN=/empower/evaluator</subject_name>"));
    let publish = perm
        .split("<publish>")
        .nth(1)
        .unwrap()
        .split("</publish>")
        .next()
        .unwrap();
    assert!(publish.contains("<topic>rt/empower/eval</topic>"));
    assert!(!publish.contains("policy"), "{publish}");
    let subscribe = perm.split("<subscribe>").nth(1).unwrap();
    assert!(subscribe.contains("<topic>rt/empower/policy</topic>"));
    assert!(perm.contains("<default>DENY</default>"));

    // A signature by another CA does not verify against this one.
    let other = fresh("other");
    assert!(empower(&["security", "create-keystore", p(&other)])
        .status
        .success());
    let o = openssl(&[
        "smime",
        "-verify",
        "-text",
        "-in",
        p(&e.join("permissions.p7s")),
        "-CAfile",
        p(&other.join("public/ca.cert.pem")),
    ]);
    assert!(!o.status.success(), "verified against another CA");

    // Refused: a second keystore in the same folder, an enclave outside a
    // keystore, names ROS 2 refuses.
    let o = empower(&["security", "create-keystore", p(&ks)]);
    assert!(
        !o.status.success() && text(&o).contains("already a keystore"),
        "{}",
        text(&o)
    );
    let o = empower(&["security", "create-enclave", p(&ks.join("public")), "/a"]);
    assert!(
        !o.status.success() && text(&o).contains("not a keystore"),
        "{}",
        text(&o)
    );
    for bad in ["relative", "/a b", "/a//b"] {
        let o = empower(&["security", "create-enclave", p(&ks), bad]);
        assert!(!o.status.success(), "{bad}: {}", text(&o));
        assert!(text(&o).contains("enclave name"), "{bad}: {}", text(&o));
    }
    let _ = std::fs::remove_dir_all(&ks);
    let _ = std::fs::remove_dir_all(&other);
}

/// DDS Security over the ros2 transport: enclaves of one keystore talk
/// (payload lengths that are and are not a multiple of 4), an
/// unauthenticated participant on the same domain hears nothing and is
/// not heard.
mod dds {
    use super::*;
    use empower::transport::ros2::{Ros2Config, Ros2Transport};
    use empower::transport::topics::{Qos, Topic};
    use empower::transport::{RawPublisher, RawSubscriber, Transport};
    use std::time::{Duration, Instant};

    fn transport(domain: u16, name: &str, enclave: Option<PathBuf>) -> Ros2Transport {
        Ros2Transport::new(&Ros2Config {
            domain_id: domain,
            localhost_only: true,
            node_name: name.into(),
            node_namespace: "/".into(),
            enclave,
        })
        .unwrap()
    }

    /// A CDR message whose body is `14 + 4 + extra` bytes.
    fn msg(i: u32, extra: usize) -> Vec<u8> {
        let mut v = vec![0, 1, 0, 0];
        v.extend_from_slice(b"PLAINTEXT-MARK");
        v.extend_from_slice(&i.to_le_bytes());
        v.extend(std::iter::repeat_n(7u8, extra));
        v
    }

    /// Messages `sub` took within `wait` while `publ` published.
    fn heard(publ: &dyn Transport, sub: &dyn Transport, topic: &Topic, wait: Duration) -> usize {
        heard_sized(publ, sub, topic, wait, 0)
    }

    /// As [`heard`], with messages `extra` bytes longer (large ones go out
    /// in fragments).
    fn heard_sized(
        publ: &dyn Transport,
        sub: &dyn Transport,
        topic: &Topic,
        wait: Duration,
        extra: usize,
    ) -> usize {
        let mut s = sub.subscriber(topic).unwrap();
        let mut p = publ.publisher(topic).unwrap();
        count_heard(p.as_mut(), s.as_mut(), wait, extra)
    }

    /// Messages `s` took within `wait` while `p` published (each must be
    /// one of them: it carries the marker).
    fn count_heard(
        p: &mut dyn RawPublisher,
        s: &mut dyn RawSubscriber,
        wait: Duration,
        extra: usize,
    ) -> usize {
        let (t0, mut n, mut i) = (Instant::now(), 0, 0u32);
        while t0.elapsed() < wait {
            p.publish(&msg(i, extra + i as usize % 4)).unwrap();
            i += 1;
            while let Some(m) = s.recv_timeout(Duration::from_millis(50)).unwrap() {
                assert!(m.windows(14).any(|w| w == b"PLAINTEXT-MARK"));
                n += 1;
            }
        }
        n
    }

    /// Frames on the loopback interface, counted by a thread while the
    /// capture is open (an AF_PACKET socket: root only).
    struct Capture {
        stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
        thread: std::thread::JoinHandle<(usize, usize)>,
    }

    impl Capture {
        /// Starts counting frames, and those that hold `needle`; `None`
        /// without the right to capture.
        fn start(needle: &'static [u8]) -> Option<Capture> {
            let proto = (libc::ETH_P_ALL as u16).to_be();
            // SAFETY: plain socket calls on a descriptor this function owns;
            // every struct passed is zero-initialised and sized as the
            // kernel expects.
            let fd = unsafe {
                let fd = libc::socket(libc::AF_PACKET, libc::SOCK_RAW, proto as i32);
                if fd < 0 {
                    return None;
                }
                let mut addr: libc::sockaddr_ll = std::mem::zeroed();
                addr.sll_family = libc::AF_PACKET as u16;
                addr.sll_protocol = proto;
                addr.sll_ifindex = libc::if_nametoindex(c"lo".as_ptr()) as i32;
                let len = std::mem::size_of::<libc::sockaddr_ll>() as u32;
                let big: libc::c_int = 32 << 20;
                let tv = libc::timeval {
                    tv_sec: 0,
                    tv_usec: 100_000,
                };
                // SAFETY (of each call): `v` is a live value of the option's type.
                let set = |opt, v: *const libc::c_void, n: usize| {
                    libc::setsockopt(fd, libc::SOL_SOCKET, opt, v, n as libc::socklen_t) == 0
                };
                if libc::bind(fd, (&addr as *const libc::sockaddr_ll).cast(), len) != 0
                    || !set(
                        libc::SO_RCVBUFFORCE,
                        (&big as *const libc::c_int).cast(),
                        std::mem::size_of::<libc::c_int>(),
                    )
                    || !set(
                        libc::SO_RCVTIMEO,
                        (&tv as *const libc::timeval).cast(),
                        std::mem::size_of::<libc::timeval>(),
                    )
                {
                    libc::close(fd);
                    return None;
                }
                fd
            };
            let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
            let flag = stop.clone();
            let thread = std::thread::spawn(move || {
                let (mut frames, mut marked) = (0, 0);
                let mut buf = vec![0u8; 1 << 16];
                while !flag.load(std::sync::atomic::Ordering::Relaxed) {
                    // SAFETY: `buf` is writable for its length.
                    let n = unsafe { libc::recv(fd, buf.as_mut_ptr().cast(), buf.len(), 0) };
                    if n > 0 {
                        frames += 1;
                        let f = &buf[..n as usize];
                        marked += usize::from(f.windows(needle.len()).any(|w| w == needle));
                    }
                }
                // SAFETY: the descriptor is this thread's and closed once.
                unsafe { libc::close(fd) };
                (frames, marked)
            });
            Some(Capture { stop, thread })
        }

        /// (frames seen, frames holding the needle).
        fn finish(self) -> (usize, usize) {
            self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
            self.thread.join().unwrap()
        }
    }

    fn topic(name: &str) -> Topic {
        Topic {
            name: name.into(),
            ros_type: "std_msgs/msg/String".into(),
            qos: Qos::MONITOR,
        }
    }

    /// A fresh keystore `name` of `domain` with these enclaves, each with
    /// its extra `create-enclave` arguments.
    fn keystore(name: &str, domain: u16, enclaves: &[(&str, &[&str])]) -> PathBuf {
        let ks = fresh(name);
        let d = domain.to_string();
        let o = empower(&["security", "create-keystore", p(&ks), "--domain-id", &d]);
        assert!(o.status.success(), "{}", text(&o));
        for (e, extra) in enclaves {
            let mut args = vec!["security", "create-enclave", p(&ks), e, "--domain-id", &d];
            args.extend_from_slice(extra);
            let o = empower(&args);
            assert!(o.status.success(), "{}", text(&o));
        }
        ks
    }

    #[test]
    fn only_enclaves_of_the_keystore_talk() {
        if !have_openssl() {
            return;
        }
        let domain = 61;
        let ks = keystore("dds", domain, &[("/sec/a", &[]), ("/sec/b", &[])]);
        let enclave = |n: &str| Some(empower::security::enclave_dir(&ks, n));
        let a = transport(domain, "a", enclave("/sec/a"));
        let b = transport(domain, "b", enclave("/sec/b"));
        // What goes over the loopback while the enclaves talk: the
        // marker every message carries must not be in any frame; while two
        // unauthenticated participants talk, it is (the capture works).
        let secure_capture = Capture::start(b"PLAINTEXT-MARK");
        let ab = heard(&a, &b, &topic("/sec/x"), Duration::from_secs(6));
        // Messages of 60 KB, the largest RustDDS 0.15.1 delivers secured:
        // a sample that needs fragments (from ~64 KB) never arrives
        // (docs/system.md, "DDS Security").
        let ab_big = heard_sized(&a, &b, &topic("/sec/v"), Duration::from_secs(3), 60_000);
        let secure_frames = secure_capture.map(Capture::finish);
        assert!(ab_big > 5, "large secure messages arrive: {ab_big}");
        let plain = transport(domain, "plain", None);
        let a_plain = heard(&a, &plain, &topic("/sec/y"), Duration::from_secs(3));
        let plain_b = heard(&plain, &b, &topic("/sec/z"), Duration::from_secs(3));
        // The control: two unauthenticated participants, in plaintext.
        let plain2 = transport(domain, "plain2", None);
        let plain_capture = Capture::start(b"PLAINTEXT-MARK");
        let plain_plain = heard(&plain, &plain2, &topic("/sec/w"), Duration::from_secs(3));
        let plain_frames = plain_capture.map(Capture::finish);
        assert!(
            plain_plain > 10,
            "two plain participants talk: {plain_plain}"
        );
        eprintln!(
            "secure a -> secure b: {ab} (and {ab_big} of 60 KB); a -> unauthenticated: {a_plain}; unauthenticated -> b: {plain_b}"
        );
        match (secure_frames, plain_frames) {
            (Some((frames, marked)), Some((plain_frames, plain_marked))) => {
                eprintln!(
                    "loopback while secure: {frames} frames, {marked} with the plaintext; \
                     while two unauthenticated participants talk: {plain_frames} \
                     frames, {plain_marked} with it"
                );
                assert!(frames > ab, "the capture saw the secure traffic: {frames}");
                assert_eq!(
                    marked, 0,
                    "a secure message crossed the loopback in plaintext"
                );
                assert!(
                    plain_marked > 0,
                    "the capture sees plaintext where there is some"
                );
            }
            _ => eprintln!("no packet capture (needs root): the plaintext check is skipped"),
        }
        assert!(ab > 10, "two enclaves of one keystore talk: {ab}");
        assert_eq!(
            a_plain, 0,
            "an unauthenticated participant read a secure topic"
        );
        assert_eq!(
            plain_b, 0,
            "a secure reader took an unauthenticated writer's message"
        );
        let _ = std::fs::remove_dir_all(&ks);
    }

    /// An enclave may publish only the topics its signed permissions name.
    #[test]
    fn an_enclave_publishes_only_its_permitted_topics() {
        if !have_openssl() {
            return;
        }
        let domain = 62;
        // A ROS 2 node also publishes its graph (ros2-client makes the
        // writer with the node).
        let only = ["--publish", "rt/sec/allowed,ros_discovery_info"];
        let ks = keystore(
            "dds-perm",
            domain,
            &[("/sec/reader", &[]), ("/sec/writer", &only)],
        );
        let enclave = |n: &str| Some(empower::security::enclave_dir(&ks, n));
        let reader = transport(domain, "reader", enclave("/sec/reader"));
        let writer = transport(domain, "writer", enclave("/sec/writer"));
        let allowed = heard(
            &writer,
            &reader,
            &topic("/sec/allowed"),
            Duration::from_secs(4),
        );
        // The publisher of a topic the permissions lack is refused, or if
        // made, reaches nobody.
        let t = topic("/sec/denied");
        let mut s = reader.subscriber(&t).unwrap();
        let (refused, denied) = match writer.publisher(&t) {
            Err(e) => (Some(e.to_string()), 0),
            Ok(mut p) => (
                None,
                count_heard(p.as_mut(), s.as_mut(), Duration::from_secs(2), 0),
            ),
        };
        eprintln!(
            "permitted topic: {allowed} heard; denied topic: refused {refused:?}, {denied} heard"
        );
        assert!(allowed > 10, "the permitted topic is heard: {allowed}");
        assert_eq!(
            denied, 0,
            "a topic outside the permissions reached a reader"
        );
        let _ = std::fs::remove_dir_all(&ks);
    }
}
