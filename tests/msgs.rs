//! empower_msgs: CDR bytes against a hand-derived layout, round trips,
//! malformed input, and agreement with the `.msg` files and with serde CDR.

use empower::msgs::convert::{ValidBatch, WireError};
use empower::msgs::*;

fn weights() -> PolicyWeights {
    PolicyWeights {
        header: MsgHeader {
            stamp: Time { sec: 1, nanosec: 2 },
            frame_id: "f".into(),
            run_id: "r".into(),
            publisher: "l".into(),
            seq: 3,
        },
        policy_version: 4,
        env_steps: 5,
        phase_env_steps: 6,
        algorithm: "ab".into(),
        phase: String::new(),
        evaluate: true,
        layout: "rows-v1".into(),
        shapes: vec![LayerShape { rows: 2, cols: 3 }],
        data: vec![1.0, -2.0],
        checksum: 0x0102_0304_0506_0708,
        data_f16: Vec::new(),
    }
}

#[test]
fn policy_weights_bytes_match_hand_derived_cdr() {
    #[rustfmt::skip]
    let want: Vec<u8> = vec![
        0x00, 0x01, 0x00, 0x00,             // CDR_LE encapsulation
        1, 0, 0, 0,                         //  0 stamp.sec
        2, 0, 0, 0,                         //  4 stamp.nanosec
        2, 0, 0, 0, b'f', 0,                //  8 frame_id (len incl. NUL)
        0, 0,                               // 14 pad to 4
        2, 0, 0, 0, b'r', 0,                // 16 run_id
        0, 0,                               // 22 pad to 4
        2, 0, 0, 0, b'l', 0,                // 24 publisher
        0, 0,                               // 30 pad to 8
        3, 0, 0, 0, 0, 0, 0, 0,             // 32 seq
        4, 0, 0, 0, 0, 0, 0, 0,             // 40 policy_version
        5, 0, 0, 0, 0, 0, 0, 0,             // 48 env_steps
        6, 0, 0, 0, 0, 0, 0, 0,             // 56 phase_env_steps
        3, 0, 0, 0, b'a', b'b', 0,          // 64 algorithm
        0,                                  // 71 pad
        1, 0, 0, 0, 0,                      // 72 phase ""
        1,                                  // 77 evaluate
        0, 0,                               // 78 pad
        8, 0, 0, 0,                         // 80 layout (len incl. NUL)
        b'r', b'o', b'w', b's', b'-', b'v', b'1', 0,
        1, 0, 0, 0,                         // 92 shapes: 1 element
        2, 0, 0, 0, 3, 0, 0, 0,             // 96 rows, cols
        2, 0, 0, 0,                         // 104 data: 2 floats
        0x00, 0x00, 0x80, 0x3f,             // 108 1.0f32
        0x00, 0x00, 0x00, 0xc0,             // 112 -2.0f32
        0, 0, 0, 0,                         // 116 pad to 8
        8, 7, 6, 5, 4, 3, 2, 1,             // 120 checksum
        0, 0, 0, 0,                         // 128 data_f16: empty
    ];
    let bytes = weights().encode();
    assert_eq!(bytes, want);
    assert_eq!(PolicyWeights::decode(&bytes).unwrap(), weights());
    // Recorded before data_f16 existed: the same message without it.
    let old = &want[..want.len() - 4];
    assert_eq!(PolicyWeights::decode(old).unwrap(), weights());
    let v = WeightsView::parse(old).unwrap();
    assert_eq!(
        (&v.data[..], v.checksum),
        (&[1.0, -2.0][..], weights().checksum)
    );

    // In half precision: data empty, the values as binary16 bits
    // (1.0 = 0x3c00, -2.0 = 0xc000).
    let mut half = weights();
    half.data.clear();
    half.data_f16 = vec![0x3c00, 0xc000];
    // Byte indices here count the 4-byte encapsulation (body offset + 4).
    let bytes = half.encode();
    assert_eq!(&bytes[..108], &want[..108], "up to data");
    assert_eq!(&bytes[108..112], &[0, 0, 0, 0], "data: empty (no padding)");
    assert_eq!(&bytes[112..116], &[0, 0, 0, 0], "pad to 8");
    assert_eq!(&bytes[116..124], &[8, 7, 6, 5, 4, 3, 2, 1], "checksum");
    assert_eq!(
        &bytes[124..],
        &[2, 0, 0, 0, 0x00, 0x3c, 0x00, 0xc0],
        "data_f16"
    );
    assert_eq!(PolicyWeights::decode(&bytes).unwrap(), half);
    let v = WeightsView::parse(&bytes).unwrap();
    assert_eq!(&v.data[..], &[1.0, -2.0]);
    assert_eq!(v.precision, empower::nn::Precision::F16);
}

/// A half-precision message's checksum is of the values a receiver acts on
/// (the halves widened); both decoders widen them and check it, and a
/// message that carries both float32 and half values is refused.
#[test]
fn half_precision_weights_are_checked_as_widened() {
    let p = empower::nn::Params {
        shapes: empower::nn::Shapes(vec![(2, 2), (1, 2)]),
        data: vec![1.0 / 3.0, 2.0, -0.1, 4.0, 5.5, 1e-3],
        layout: empower::nn::Layout::Mlp,
    };
    let w = PolicyWeights::half_precision(p.clone()).unwrap();
    assert!(w.data.is_empty());
    assert_eq!(w.data_f16[0], 0x3555);
    let back = w.to_params().unwrap();
    assert_eq!(back.data, empower::nn::precision::rounded(&p.data));
    assert_eq!(back.data[0], 0.333_251_95);
    assert_eq!(w.checksum, empower::nn::Params::checksum_of(&back.data));
    let bytes = w.encode();
    let v = WeightsView::parse(&bytes).unwrap();
    assert_eq!(v.to_params().unwrap(), back);
    assert_eq!(
        PolicyWeights::decode(&bytes)
            .unwrap()
            .take_params()
            .unwrap(),
        back
    );
    let mut bad = w.clone();
    bad.data_f16[1] ^= 1;
    assert!(matches!(bad.to_params(), Err(WireError::Checksum { .. })));
    assert!(WeightsView::parse(&bad.encode())
        .unwrap()
        .check(&back.shapes)
        .is_err());
    let mut both = w.clone();
    both.data = back.data.clone();
    let e = both.to_params().unwrap_err();
    assert!(
        matches!(
            e,
            WireError::TwoPrecisions {
                data: 6,
                half: 6,
                ..
            }
        ),
        "{e}"
    );
    let e = WeightsView::parse(&both.encode()).unwrap_err();
    assert!(e.to_string().contains("both carry values"), "{e}");
    // Beyond binary16's range a weight cannot be sent so.
    let big = empower::nn::Params {
        data: vec![1.0, 7e4, 0.0, 0.0, 0.0, 0.0],
        ..p
    };
    assert_eq!(PolicyWeights::half_precision(big).unwrap_err(), (1, 7e4));
}

#[test]
fn empty_sequences_add_no_padding() {
    // An empty float64[] is just its count: the next uint8 follows directly.
    let m = EmpowermentMap {
        units: "b".into(),
        ..Default::default()
    };
    let bytes = m.encode();
    let back = EmpowermentMap::decode(&bytes).unwrap();
    assert_eq!(back, m);
}

fn samples() -> Vec<Vec<u8>> {
    let mut b = TransitionBatch {
        num_envs: 2,
        steps: 2,
        states: vec![1, 2, 3, 4],
        goals: vec![-1, 7, -1, 7],
        actions: vec![0, 1, 2, 4],
        rewards: vec![0.5, 0.25, 0.0, 1.0],
        dones: vec![false, true, false, true],
        next_states: vec![2, 3, 4, 5],
        last_states: vec![1, 1],
        last_goals: vec![-1, 3],
        episode_returns: vec![1.5],
        behaviour_log_probs: vec![-0.5, -1.0, -2.0, -0.25],
        phase: "pretrain".into(),
        ..Default::default()
    };
    b.header.run_id = "run".into();
    assert!(ValidBatch::check(b.clone(), 6).is_ok());
    // Without log-probabilities (a run without policy lag) too.
    let mut plain = b.clone();
    plain.behaviour_log_probs.clear();
    assert!(ValidBatch::check(plain, 6).is_ok());
    // Each check names what failed.
    let err = |f: &dyn Fn(&mut TransitionBatch), n: usize| {
        let mut bad = b.clone();
        f(&mut bad);
        ValidBatch::check(bad, n).unwrap_err()
    };
    assert_eq!(
        err(&|_| {}, 5),
        WireError::State {
            worker: b.worker_id,
            state: 5,
            n_states: 5
        }
    );
    assert_eq!(err(&|b| b.actions[1] = 5, 6), WireError::Action(5));
    assert_eq!(
        err(
            &|b| {
                b.rewards.pop();
            },
            6
        )
        .to_string(),
        "TransitionBatch.rewards: 3 entries, num_envs × steps = 4"
    );
    assert_eq!(
        err(&|b| b.last_goals.push(0), 6).to_string(),
        "TransitionBatch.last_goals: 3 entries, num_envs = 2"
    );
    assert_eq!(
        err(&|b| b.behaviour_log_probs.truncate(3), 6).to_string(),
        "TransitionBatch.behaviour_log_probs: 3 entries, 0 or num_envs × steps = 4"
    );
    assert_eq!(
        err(&|b| b.behaviour_log_probs[2] = f32::NAN, 6).to_string(),
        "TransitionBatch.behaviour_log_probs: NaN is not a log-probability (expected ≤ 0)"
    );
    assert_eq!(
        err(&|b| b.behaviour_log_probs[2] = 0.5, 6),
        WireError::LogProb(0.5)
    );
    let g = GridMap {
        name: "x".into(),
        rows: 1,
        cols: 3,
        walls: vec![1, 0, 1],
        slip: 0.2,
        start_row: -1,
        start_col: -1,
        ..Default::default()
    };
    let e = EvalResult {
        mean_return: 3.5,
        success_rate: f64::NAN,
        ..Default::default()
    };
    let t = TrainStats {
        entropy: 1.2,
        batch_workers: vec![0, 1],
        batch_env_steps: vec![512, 1024],
        batch_versions: vec![7, 6],
        ..Default::default()
    };
    let em = EmpowermentMap {
        values: vec![1.0, 2.0],
        kind: EmpowermentMap::KIND_DISCOUNTED,
        ..Default::default()
    };
    vec![
        b.encode(),
        g.encode(),
        e.encode(),
        t.encode(),
        em.encode(),
        weights().encode(),
        PolicyWeights {
            data: Vec::new(),
            data_f16: vec![0x3c00, 0xc000],
            ..weights()
        }
        .encode(),
    ]
}

#[test]
fn every_message_round_trips() {
    let s = samples();
    let b = TransitionBatch::decode(&s[0]).unwrap();
    assert_eq!(b.encode(), s[0]);
    assert_eq!(b.goals, vec![-1, 7, -1, 7]);
    assert_eq!(GridMap::decode(&s[1]).unwrap().encode(), s[1]);
    // NaN != NaN, so compare bytes.
    assert_eq!(EvalResult::decode(&s[2]).unwrap().encode(), s[2]);
    assert_eq!(TrainStats::decode(&s[3]).unwrap().encode(), s[3]);
    assert_eq!(EmpowermentMap::decode(&s[4]).unwrap().encode(), s[4]);
}

/// An independent CDR codec, serde's (`cdr-encoding`, what RustDDS and
/// ros2-client use for typed endpoints), gives every message the bytes of
/// ours (after our 4-byte encapsulation header) and reads ours back.
#[test]
fn serde_cdr_gives_our_bytes() {
    use byteorder::LittleEndian;
    use rustdds::cdr_encoding::{from_bytes, to_vec};
    fn same<T: Message + serde::Serialize + serde::de::DeserializeOwned>(bytes: &[u8]) {
        let ours = T::decode(bytes).unwrap();
        let theirs = to_vec::<T, LittleEndian>(&ours).unwrap();
        assert_eq!(theirs, bytes[4..], "{}", T::NAME);
        let (back, _) = from_bytes::<T, LittleEndian>(&bytes[4..]).unwrap();
        assert_eq!(back.encode(), bytes, "{}", T::NAME);
    }
    let s = samples();
    same::<TransitionBatch>(&s[0]);
    same::<GridMap>(&s[1]);
    same::<EvalResult>(&s[2]);
    same::<TrainStats>(&s[3]);
    same::<EmpowermentMap>(&s[4]);
    same::<PolicyWeights>(&s[5]);
}

#[test]
fn truncated_or_corrupt_messages_are_errors_not_panics() {
    let s = samples();
    for (k, bytes) in s.iter().enumerate() {
        // A weights message cut just before data_f16 is one recorded before
        // that field existed: it decodes (a half-precision one then carries
        // no values, which the shapes' check refuses).
        let before_f16 = match k {
            5 => Some(bytes.len() - 4),
            6 => Some(bytes.len() - 8),
            _ => None,
        };
        for len in 0..bytes.len() - 3 {
            if Some(len) == before_f16 {
                let w = PolicyWeights::decode(&bytes[..len]).unwrap();
                let full = PolicyWeights::decode(bytes).unwrap();
                assert_eq!(w.data, full.data, "message {k} cut before data_f16");
                assert!(w.data_f16.is_empty());
                continue;
            }
            let r = match k {
                0 => TransitionBatch::decode(&bytes[..len]).map(|_| ()),
                1 => GridMap::decode(&bytes[..len]).map(|_| ()),
                2 => EvalResult::decode(&bytes[..len]).map(|_| ()),
                3 => TrainStats::decode(&bytes[..len]).map(|_| ()),
                4 => EmpowermentMap::decode(&bytes[..len]).map(|_| ()),
                _ => PolicyWeights::decode(&bytes[..len]).map(|_| ()),
            };
            assert!(r.is_err(), "message {k} truncated to {len} bytes decoded");
        }
    }
    // A sequence count far beyond the message: an error naming the field.
    let mut w = weights().encode();
    w[4 + 104..4 + 108].copy_from_slice(&u32::MAX.to_le_bytes());
    let e = PolicyWeights::decode(&w).unwrap_err().to_string();
    assert!(e.contains("PolicyWeights.data"), "{e}");
    // Big-endian encapsulation is refused.
    let mut w = weights().encode();
    w[1] = 0;
    assert!(PolicyWeights::decode(&w).is_err());
    // Trailing garbage (an oversized message) is refused.
    let mut w = weights().encode();
    w.extend_from_slice(&[0; 16]);
    let e = PolicyWeights::decode(&w).unwrap_err().to_string();
    assert!(e.contains("after the last field"), "{e}");
    // Another type's bytes: error, not panic.
    assert!(PolicyWeights::decode(&s[0]).is_err());
}

#[test]
fn weights_shape_and_checksum_are_checked() {
    let p = empower::nn::Params {
        shapes: empower::nn::Shapes(vec![(2, 2), (1, 2)]),
        data: vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0],
        layout: empower::nn::Layout::Mlp,
    };
    let w = PolicyWeights::from_params(&p);
    assert_eq!(w.to_params().unwrap(), p);
    let mut bad = w.clone();
    bad.data[0] = 9.0;
    assert!(matches!(bad.to_params(), Err(WireError::Checksum { .. })));
    let mut bad = w.clone();
    bad.shapes[0].rows = 3;
    assert!(matches!(
        bad.to_params(),
        Err(WireError::WeightsLength {
            need: 8,
            have: 6,
            ..
        })
    ));
    let mut bad = PolicyWeights::from_params(&empower::nn::Params {
        data: vec![1.0, f32::NAN, 3.0, 4.0, f32::INFINITY, 6.0],
        ..p.clone()
    });
    assert_eq!(
        bad.take_params().unwrap_err(),
        WireError::NotFinite {
            version: 0,
            count: 2
        }
    );
}

/// The layout travels with the weights, and a layout this build does not
/// know is refused (by the copy and by the in-place read alike).
#[test]
fn weights_carry_their_layout() {
    use empower::msgs::WeightsView;
    use empower::nn::Layout;
    let p = empower::nn::Params {
        shapes: empower::nn::Shapes(vec![(2, 3), (1, 2), (2, 2), (1, 2)]),
        data: (0..14).map(|i| i as f32).collect(),
        layout: Layout::Rows,
    };
    let w = PolicyWeights::from_params(&p);
    assert_eq!(w.layout, "rows-v1");
    let bytes = w.encode();
    assert_eq!(
        PolicyWeights::decode(&bytes).unwrap().to_params().unwrap(),
        p
    );
    let v = WeightsView::parse(&bytes).unwrap();
    assert_eq!(v.layout(), Ok(Layout::Rows));
    assert_eq!(v.to_params().unwrap(), p);
    let mut bad = w.clone();
    bad.layout = "rows-v2".into();
    let e = bad.to_params().unwrap_err();
    assert!(matches!(e, WireError::Layout { .. }), "{e}");
    assert!(e.to_string().contains("rows-v2"), "{e}");
    let bytes = bad.encode();
    let v = WeightsView::parse(&bytes).unwrap();
    assert!(v.check(&v.layer_shapes()).is_err());
    assert!(v.to_params().is_err());
}

/// Field names and order of each `.msg` file (constants and comments skipped).
fn msg_fields(text: &str) -> Vec<String> {
    text.lines()
        .map(|l| l.split('#').next().unwrap().trim())
        .filter(|l| !l.is_empty() && !l.contains('='))
        .map(|l| l.split_whitespace().nth(1).unwrap().to_string())
        .collect()
}

fn struct_fields<T: serde::Serialize>(v: &T) -> Vec<String> {
    match serde_json::to_value(v).unwrap() {
        serde_json::Value::Object(m) => m.keys().cloned().collect(),
        _ => panic!("not a struct"),
    }
}

#[test]
fn structs_match_the_msg_files() {
    assert_eq!(
        msg_fields(PolicyWeights::MSG_TEXT),
        struct_fields(&PolicyWeights::default())
    );
    assert_eq!(
        msg_fields(TransitionBatch::MSG_TEXT),
        struct_fields(&TransitionBatch::default())
    );
    assert_eq!(
        msg_fields(GridMap::MSG_TEXT),
        struct_fields(&GridMap::default())
    );
    assert_eq!(
        msg_fields(EmpowermentMap::MSG_TEXT),
        struct_fields(&EmpowermentMap::default())
    );
    assert_eq!(
        msg_fields(EvalResult::MSG_TEXT),
        struct_fields(&EvalResult::default())
    );
    assert_eq!(
        msg_fields(TrainStats::MSG_TEXT),
        struct_fields(&TrainStats::default())
    );
    assert_eq!(
        msg_fields(PolicyRows::MSG_TEXT),
        struct_fields(&PolicyRows::default())
    );
    let hdr = include_str!("../msg/msg/MsgHeader.msg");
    assert_eq!(msg_fields(hdr), struct_fields(&MsgHeader::default()));
    // Schema text as rosbag2 writes it, dependencies after separators.
    let s = PolicyWeights::schema_text();
    assert!(s.starts_with(PolicyWeights::MSG_TEXT));
    assert!(s.contains(&format!(
        "{}\nMSG: empower_msgs/LayerShape\n",
        "=".repeat(80)
    )));
    assert_eq!(PolicyWeights::ros_type(), "empower_msgs/msg/PolicyWeights");
    assert_eq!(
        PolicyWeights::dds_type(),
        "empower_msgs::msg::dds_::PolicyWeights_"
    );
}

/// Python 3 keywords (incl. soft ones the generators reject) and C++
/// keywords / alternative tokens: a field named like one breaks the stock
/// rosidl generators (`self.lambda = …` is a SyntaxError).
const KEYWORDS: &[&str] = &[
    // Python
    "False",
    "None",
    "True",
    "and",
    "as",
    "assert",
    "async",
    "await",
    "break",
    "class",
    "continue",
    "def",
    "del",
    "elif",
    "else",
    "except",
    "finally",
    "for",
    "from",
    "global",
    "if",
    "import",
    "in",
    "is",
    "lambda",
    "nonlocal",
    "not",
    "or",
    "pass",
    "raise",
    "return",
    "try",
    "while",
    "with",
    "yield",
    "match",
    "case",
    "print",
    "exec",
    // C++
    "alignas",
    "alignof",
    "and_eq",
    "asm",
    "auto",
    "bitand",
    "bitor",
    "bool",
    "catch",
    "char",
    "char8_t",
    "char16_t",
    "char32_t",
    "compl",
    "concept",
    "const",
    "consteval",
    "constexpr",
    "constinit",
    "const_cast",
    "co_await",
    "co_return",
    "co_yield",
    "decltype",
    "default",
    "delete",
    "do",
    "double",
    "dynamic_cast",
    "enum",
    "explicit",
    "export",
    "extern",
    "float",
    "friend",
    "goto",
    "inline",
    "int",
    "long",
    "mutable",
    "namespace",
    "new",
    "noexcept",
    "not_eq",
    "nullptr",
    "operator",
    "or_eq",
    "private",
    "protected",
    "public",
    "register",
    "reinterpret_cast",
    "requires",
    "short",
    "signed",
    "sizeof",
    "static",
    "static_assert",
    "static_cast",
    "struct",
    "switch",
    "template",
    "this",
    "thread_local",
    "throw",
    "typedef",
    "typeid",
    "typename",
    "union",
    "unsigned",
    "using",
    "virtual",
    "void",
    "volatile",
    "wchar_t",
    "xor",
    "xor_eq",
];

/// Every field and constant of every `.msg` file in `msg/msg/` is
/// snake_case (constants UPPER_CASE) and no keyword of Python or C++.
#[test]
fn no_msg_field_is_a_keyword() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/msg/msg");
    let mut checked = 0;
    for e in std::fs::read_dir(dir).unwrap() {
        let path = e.unwrap().path();
        if path.extension().is_none_or(|x| x != "msg") {
            continue;
        }
        let text = std::fs::read_to_string(&path).unwrap();
        for line in text.lines() {
            let line = line.split('#').next().unwrap().trim();
            let Some(name) = line.split_whitespace().nth(1) else {
                continue;
            };
            let (name, constant) = match name.split_once('=') {
                Some((n, _)) => (n, true),
                None => (name, false),
            };
            assert!(
                !KEYWORDS.contains(&name) && !KEYWORDS.contains(&name.to_lowercase().as_str()),
                "{}: field `{name}` is a Python or C++ keyword",
                path.display()
            );
            let ok = name.chars().next().is_some_and(|c| c.is_ascii_alphabetic())
                && name.chars().all(|c| {
                    c == '_'
                        || c.is_ascii_digit()
                        || if constant {
                            c.is_ascii_uppercase()
                        } else {
                            c.is_ascii_lowercase()
                        }
                });
            assert!(ok, "{}: `{name}` is not snake_case", path.display());
            checked += 1;
        }
    }
    assert!(checked > 50, "read the .msg files ({checked} names)");
}

/// A rollout of batches older than the update's weights is stale and
/// carries the batches' behaviour log-probabilities; without them it is
/// refused (nothing to correct by); batches of the update's own version
/// make an on-policy rollout, unless the weights went out in half
/// precision (the workers acted on the rounded policy).
#[test]
fn older_batches_make_a_stale_rollout_only_with_their_log_probabilities() {
    use empower::msgs::convert::rollout_from_batches;
    use empower::nn::Precision::{F16, F32};
    let b = TransitionBatch::decode(&samples()[0]).unwrap();
    let at = |version: u64, logp: bool| {
        let mut b = b.clone();
        b.policy_version = version;
        if !logp {
            b.behaviour_log_probs.clear();
        }
        ValidBatch::check(b, 6).unwrap()
    };
    let fresh = rollout_from_batches(&[at(7, false)], 7, F32).unwrap();
    assert!(!fresh.stale);
    let late = rollout_from_batches(&[at(7, true), at(6, true)], 7, F32).unwrap();
    assert!(late.stale);
    // Time-major, worker after worker within each step (2 envs × 2 steps
    // each: the sample's [-0.5, -1.0 | -2.0, -0.25]).
    assert_eq!(
        late.behaviour_logp,
        [-0.5, -1.0, -0.5, -1.0, -2.0, -0.25, -2.0, -0.25]
    );
    let e = rollout_from_batches(&[at(7, true), at(6, false)], 7, F32).unwrap_err();
    assert_eq!(
        e,
        WireError::NoBehaviour {
            worker: 0,
            version: 6,
            update: 7
        }
    );
    assert!(rollout_from_batches(&[at(7, true)], 7, F16).unwrap().stale);
    assert_eq!(
        rollout_from_batches(&[at(7, false)], 7, F16).unwrap_err(),
        WireError::NoBehaviour {
            worker: 0,
            version: 7,
            update: 7
        }
    );
}
