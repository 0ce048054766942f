//! `empower bench cdr`: the largest message of a run, `PolicyWeights` of
//! the paper's 2×256 MLP on the large map (≈ 1.1 MB, sent at every
//! update), encoded and decoded by our CDR codec (`msgs::cdr`, what the
//! nodes' raw writers send) and by serde CDR (`cdr-encoding`, what
//! ros2-client's typed `Publisher` and `Subscription` use, one serde call
//! per float). Both must give the same bytes; the figures are what typed
//! ros2-client endpoints would cost at every update (docs/design.md).

use anyhow::{ensure, Result};
use byteorder::LittleEndian;
use empower::gridworld::Gridworld;
use empower::msgs::{Message, PolicyWeights};
use empower::rl::reinforce::{Reinforce, ReinforceConfig};
use std::time::Instant;

/// Milliseconds per call of `f`, the median of `runs` rounds of `reps`.
fn ms(runs: usize, reps: usize, mut f: impl FnMut()) -> f64 {
    let mut v: Vec<f64> = (0..runs)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..reps {
                f();
            }
            t.elapsed().as_secs_f64() * 1e3 / reps as f64
        })
        .collect();
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

pub fn bench_cdr(world: &Gridworld, runs: usize) -> Result<()> {
    let agent = Reinforce::new(ReinforceConfig::default(), world.num_states(), 1);
    let w = empower::nodes::handoff::export_weights(&agent, empower::nn::Precision::F32)
        .map_err(|(i, x)| anyhow::anyhow!("weight {i} is {x}"))?;
    let ours = w.encode();
    // Ours carries the 4-byte encapsulation header; serde CDR the body.
    let serde = rustdds::cdr_encoding::to_vec::<PolicyWeights, LittleEndian>(&w)?;
    ensure!(
        ours[4..] == serde[..],
        "the two codecs disagree on the bytes"
    );
    println!(
        "PolicyWeights of {} parameters ({} states, 2×256): {:.2} MB, both codecs give the same bytes",
        w.data.len(),
        world.num_states(),
        ours.len() as f64 / 1e6
    );
    let reps = 20;
    let enc_ours = ms(runs, reps, || {
        std::hint::black_box(w.encode());
    });
    let enc_serde = ms(runs, reps, || {
        std::hint::black_box(rustdds::cdr_encoding::to_vec::<PolicyWeights, LittleEndian>(&w).ok());
    });
    let dec_ours = ms(runs, reps, || {
        std::hint::black_box(PolicyWeights::decode(&ours).ok());
    });
    let dec_serde = ms(runs, reps, || {
        std::hint::black_box(
            rustdds::cdr_encoding::from_bytes::<PolicyWeights, LittleEndian>(&serde).ok(),
        );
    });
    println!("codec                      encode (ms)   decode (ms)");
    println!("ours (msgs::cdr)           {enc_ours:>11.3}   {dec_ours:>11.3}");
    println!("serde CDR (cdr-encoding)   {enc_serde:>11.3}   {dec_serde:>11.3}");
    println!(
        "serde CDR / ours: encode {:.1}×, decode {:.1}×",
        enc_serde / enc_ours,
        dec_serde / dec_ours
    );
    Ok(())
}
