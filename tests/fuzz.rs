//! Seeded mutation fuzzing of every parser that takes outside input: map
//! files, launch files, params files, CDR messages of every type, and bags.
//! Each gets 10,000 mutated inputs (bit flips, byte changes, insertions,
//! deletions, duplicated and truncated spans, interesting length values)
//! from a fixed seed. Every input must give a value or an error — no panic
//! (a panic fails the test), no abort (it would kill the test binary), no
//! hang (each input is timed), and no allocation larger than a bound
//! proportional to the input (a counting allocator measures the largest
//! single request made while parsing it).

use empower::msgs::convert::ValidBatch;
use empower::msgs::*;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::time::{Duration, Instant};

/// Records the largest allocation the current thread requests while armed.
struct Counting;

thread_local! {
    static ARMED: Cell<bool> = const { Cell::new(false) };
    static LARGEST: Cell<usize> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new: usize) -> *mut u8 {
        note(new);
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.realloc(ptr, layout, new) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc_zeroed(layout) }
    }
}

fn note(size: usize) {
    let _ = ARMED.try_with(|a| {
        if a.get() {
            let _ = LARGEST.try_with(|l| l.set(l.get().max(size)));
        }
    });
}

#[global_allocator]
static ALLOC: Counting = Counting;

/// Runs `f` on `input`, measuring time and the largest allocation.
fn measured<R>(input: &[u8], f: impl FnOnce(&[u8]) -> R) -> (R, usize, Duration) {
    LARGEST.with(|l| l.set(0));
    ARMED.with(|a| a.set(true));
    let t = Instant::now();
    let r = f(input);
    let took = t.elapsed();
    ARMED.with(|a| a.set(false));
    (r, LARGEST.with(|l| l.get()), took)
}

/// A seeded mutator (xorshift).
struct Mutator(u64);

impl Mutator {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }

    /// One to four random edits of `input`.
    fn mutate(&mut self, input: &[u8]) -> Vec<u8> {
        let mut v = input.to_vec();
        for _ in 0..1 + self.below(4) {
            let n = v.len();
            match self.below(8) {
                0 if n > 0 => {
                    let i = self.below(n);
                    v[i] ^= 1 << self.below(8);
                }
                1 if n > 0 => {
                    let i = self.below(n);
                    v[i] = self.next() as u8;
                }
                2 => {
                    let i = self.below(n + 1);
                    let k = 1 + self.below(8);
                    let bytes: Vec<u8> = (0..k).map(|_| self.next() as u8).collect();
                    v.splice(i..i, bytes);
                }
                3 if n > 0 => {
                    let i = self.below(n);
                    let k = (1 + self.below(16)).min(n - i);
                    v.drain(i..i + k);
                }
                4 if n > 0 => {
                    let i = self.below(n);
                    let k = (1 + self.below(64)).min(n - i);
                    let span = v[i..i + k].to_vec();
                    let j = self.below(n + 1);
                    v.splice(j..j, span);
                }
                5 if n > 0 => {
                    v.truncate(self.below(n));
                }
                6 if n >= 8 => {
                    // A length field's worst cases.
                    let interesting: [u64; 8] = [
                        0,
                        1,
                        0x7f,
                        0xffff,
                        0x7fff_ffff,
                        0xffff_ffff,
                        u64::MAX / 3,
                        u64::MAX,
                    ];
                    let val = interesting[self.below(8)];
                    let i = self.below(n - 7);
                    let w = if self.below(2) == 0 { 4 } else { 8 };
                    v[i..i + w].copy_from_slice(&val.to_le_bytes()[..w]);
                }
                _ => {
                    let i = self.below(n + 1);
                    v.insert(i, b"\n:-[]{}#.S0123456789\"'"[self.below(22)]);
                }
            }
        }
        v
    }
}

const CASES: usize = 10_000;
/// The slowest any single input may take (a hang, not a speed check).
const HANG: Duration = Duration::from_secs(5);

/// Fuzzes `parse` from `seeds`; `bound(len)` is the largest allocation
/// allowed for an input of `len` bytes.
fn fuzz<R>(
    what: &str,
    seeds: &[Vec<u8>],
    seed: u64,
    bound: impl Fn(usize) -> usize,
    mut parse: impl FnMut(&[u8]) -> R,
) -> (usize, usize) {
    let mut m = Mutator(seed);
    let (mut ok, mut largest) = (0, 0);
    for i in 0..CASES {
        let input = m.mutate(&seeds[i % seeds.len()]);
        if let Some(dump) = std::env::var_os("EMPOWER_FUZZ_DUMP") {
            std::fs::write(format!("{}/{what}_{i}", dump.to_string_lossy()), &input).unwrap();
        }
        let (r, big, took) = measured(&input, &mut parse);
        drop(r);
        assert!(
            took < HANG,
            "{what}: case {i} took {took:?}: {:?}",
            String::from_utf8_lossy(&input)
        );
        assert!(
            big <= bound(input.len()),
            "{what}: case {i} allocated {big} bytes for a {}-byte input",
            input.len()
        );
        largest = largest.max(big);
        ok += 1;
    }
    eprintln!("{what}: {ok} mutated inputs, 0 panics, largest allocation {largest} bytes");
    (ok, largest)
}

/// Parsers of text: bounded by a generous multiple of the input.
fn text_bound(len: usize) -> usize {
    64 * len + (1 << 20)
}

#[test]
fn fuzz_map_files() {
    use empower::gridworld::Map;
    let seeds: Vec<Vec<u8>> = ["open", "four_rooms", "small"]
        .iter()
        .map(|n| {
            std::fs::read(format!(
                "{}/launch_configs/maps/{n}.txt",
                env!("CARGO_MANIFEST_DIR")
            ))
            .unwrap()
        })
        .chain(std::iter::once(
            b"; a comment\n#####\n#S..#\n#####\n".to_vec(),
        ))
        .collect();
    fuzz("map files", &seeds, 1, text_bound, |b| {
        Map::parse(&String::from_utf8_lossy(b), "fuzz.txt")
    });
}

const PARAMS: &str = r#"
/**:
  ros__parameters:
    map: small
    algorithm: reinforce
    goal: [1, 1]
    seed: 3
    phases:
      - {name: pretrain, steps: 4096}
      - {name: finetune, steps: 2048, init: pretrain}
    env: {num_envs: 4, episode_length: 8, use_map_start: true}
    reinforce: {hidden: [16, 16], steps_per_update: 8}
    eval_every: 1024
    eval_episodes: 3
learner:
  ros__parameters:
    checkpoint_every: 16
"#;

#[test]
fn fuzz_params_files() {
    use empower::nodes::params::NodeParams;
    let seeds = vec![PARAMS.as_bytes().to_vec()];
    fuzz("params files", &seeds, 2, text_bound, |b| {
        NodeParams::parse(
            &String::from_utf8_lossy(b),
            "fuzz.yaml",
            "learner",
            "learner",
        )
    });
}

#[test]
fn fuzz_launch_files() {
    let dir = std::env::temp_dir().join(format!("empower_fuzz_launch_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("p.yaml"), PARAMS).unwrap();
    let seed = "run_id: fz\nruns_dir: runs\ntransport: {kind: iceoryx2, namespace: /fz}\nparams: p.yaml\nlaunch:\n  - node: {exec: recorder}\n  - node: {exec: reward}\n  - node: {exec: evaluator}\n  - node: {exec: env, name: env_0, param: [{name: worker_id, value: 0}]}\n  - node: {exec: learner, respawn: true}\n";
    let seeds = vec![seed.as_bytes().to_vec()];
    fuzz("launch files", &seeds, 3, text_bound, |b| {
        empower::launch::plan_text(&String::from_utf8_lossy(b), "fuzz.yaml", &dir, None)
    });
    let _ = std::fs::remove_dir_all(&dir);
}

/// One encoded message of every type, and a decoder of each.
fn messages() -> Vec<Vec<u8>> {
    let header = MsgHeader {
        stamp: Time { sec: 5, nanosec: 6 },
        frame_id: "map".into(),
        run_id: "run".into(),
        publisher: "learner".into(),
        seq: 9,
    };
    let weights = PolicyWeights {
        header: header.clone(),
        policy_version: 3,
        phase: "pretrain".into(),
        evaluate: true,
        shapes: vec![LayerShape { rows: 4, cols: 3 }],
        data: (0..12).map(|i| i as f32).collect(),
        checksum: empower::nn::Params::checksum_of(&(0..12).map(|i| i as f32).collect::<Vec<_>>()),
        ..Default::default()
    };
    vec![
        weights.encode(),
        TransitionBatch {
            header: header.clone(),
            num_envs: 2,
            steps: 2,
            states: vec![1, 2, 3, 4],
            goals: vec![-1; 4],
            actions: vec![0, 1, 2, 3],
            rewards: vec![0.5; 4],
            dones: vec![false, true, false, true],
            next_states: vec![2, 3, 4, 5],
            last_states: vec![5, 6],
            last_goals: vec![-1, -1],
            episode_returns: vec![1.0],
            phase: "pretrain".into(),
            ..Default::default()
        }
        .encode(),
        EvalResult {
            header: header.clone(),
            phase: "finetune".into(),
            ..Default::default()
        }
        .encode(),
        TrainStats {
            header: header.clone(),
            phase: "pretrain".into(),
            ..Default::default()
        }
        .encode(),
        GridMap {
            header: header.clone(),
            name: "small".into(),
            rows: 2,
            cols: 2,
            walls: vec![0, 1, 0, 0],
            ..Default::default()
        }
        .encode(),
        EmpowermentMap {
            header,
            map_name: "small".into(),
            units: "bits".into(),
            cell_rows: vec![0, 1],
            cell_cols: vec![0, 0],
            values: vec![1.0, 2.0],
            lower: vec![1.0, 2.0],
            upper: vec![1.0, 2.0],
            reward: vec![0.0, 1.0],
            ..Default::default()
        }
        .encode(),
        DiagnosticArray {
            status: vec![DiagnosticStatus {
                name: "/empower/learner".into(),
                values: vec![KeyValue {
                    key: "state".into(),
                    value: "running".into(),
                }],
                ..Default::default()
            }],
            ..Default::default()
        }
        .encode(),
    ]
}

#[test]
fn fuzz_cdr_messages_of_every_type() {
    let seeds = messages();
    // Decoding copies at most the input (plus small headers).
    let bound = |len: usize| 2 * len + 4096;
    fuzz("CDR messages", &seeds, 4, bound, |b| {
        (
            PolicyWeights::decode(b)
                .map(|w| w.to_params().is_ok())
                .is_ok(),
            WeightsView::parse(b).map(|v| v.to_params().is_ok()).is_ok(),
            WeightsHead::peek(b).is_some(),
            TransitionBatch::decode(b)
                .map(|t| ValidBatch::check(t, 835).is_ok())
                .is_ok(),
            EvalResult::decode(b).is_ok(),
            TrainStats::decode(b).is_ok(),
            GridMap::decode(b).is_ok(),
            EmpowermentMap::decode(b).is_ok(),
            DiagnosticArray::decode(b).is_ok(),
            empower::bag::peek_header(b).is_some(),
        )
    });
}

#[test]
fn fuzz_bags() {
    use empower::bag::{BagReader, BagWriter};
    use empower::transport::topics::Topics;
    let dir = std::env::temp_dir().join(format!("empower_fuzz_bags_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let seed_path = dir.join("seed.mcap");
    let topics = Topics::default();
    let mut w = BagWriter::create(&seed_path, &topics.all(), &all_schemas()).unwrap();
    for (i, m) in messages().iter().cycle().take(40).enumerate() {
        let t = &topics.all()[i % 7];
        w.write(&t.name, i as u64 * 1000, i as u64 * 1000, m)
            .unwrap();
        if i == 20 {
            w.flush().unwrap();
        }
    }
    w.finish().unwrap();
    let seed = std::fs::read(&seed_path).unwrap();
    let case = dir.join("case.mcap");
    // A bag may decompress to far more than its size, but no more than the
    // reader's record limit (and the messages it holds).
    let bound = |len: usize| 2 * empower::bag::reader::record_limit(len as u64) + (4 << 20);
    let (n, _) = fuzz("bags", &[seed], 5, bound, |b| {
        std::fs::write(&case, b).unwrap();
        // The summary fast path distrusts the footer and summary it reads.
        let _ = empower::bag::stats::read(&case);
        match BagReader::open(&case) {
            Ok(mut r) => {
                let n = r.by_ref().count();
                let (msgs, _) = empower::bag::read_bag(&case).unwrap();
                let (topics, _) = empower::bag::info(&msgs);
                (n, topics.len())
            }
            Err(_) => (0, 0),
        }
    });
    assert_eq!(n, CASES);
    let _ = std::fs::remove_dir_all(&dir);
}
