//! Gradient checks (central finite differences) and optimiser behaviour.

use empower::nn::categorical::{log_softmax, pg_entropy_grad};
use empower::nn::{clip_grad_norm, Activation, Adam, Input, Mat, Mlp, MlpCache, Rng, F};

/// Scalar loss of an MLP output: Σ c ⊙ y (c fixed random), so dL/dy = c.
fn loss(net: &Mlp, input: Input, c: &Mat) -> f64 {
    let mut cache = MlpCache::default();
    let y = net.forward(input, &mut cache);
    y.iter()
        .zip(c.iter())
        .map(|(a, b)| (*a as f64) * (*b as f64))
        .sum()
}

fn gradcheck(act: Activation, onehot: bool) {
    let mut rng = Rng::new(7);
    let (inp, out, batch) = (6, 3, 4);
    let mut net = Mlp::new(&[inp, 5, 4, out], act, 1.0, &mut rng);
    // Keep ReLU pre-activations away from 0 so the finite difference is valid.
    for l in &mut net.layers {
        l.b.iter_mut()
            .for_each(|b| *b = 0.1 * (rng.uniform() as F - 0.5));
    }
    let x = Mat::from_fn(batch, inp, |_, _| rng.normal() as F);
    let idx = vec![0usize, 3, 5, 3];
    let input = if onehot {
        Input::OneHot(&idx)
    } else {
        Input::Dense(&x)
    };
    let c = Mat::from_fn(batch, out, |_, _| rng.normal() as F);
    let mut cache = MlpCache::default();
    net.zero_grad();
    net.forward(input, &mut cache);
    net.backward(input, &mut cache, &c);
    let analytic: Vec<Vec<F>> = net
        .params_mut()
        .iter()
        .map(|(_, g)| g.iter().copied().collect())
        .collect();
    let eps = 1e-3f32;
    let mut worst = 0.0f64;
    for (pi, grads) in analytic.iter().enumerate() {
        for (k, &g) in grads.iter().enumerate() {
            let orig;
            {
                let mut ps = net.params_mut();
                orig = ps[pi].0.as_slice()[k];
                ps[pi].0.as_mut_slice()[k] = orig + eps;
            }
            let lp = loss(&net, input, &c);
            net.params_mut()[pi].0.as_mut_slice()[k] = orig - eps;
            let lm = loss(&net, input, &c);
            net.params_mut()[pi].0.as_mut_slice()[k] = orig;
            let num = (lp - lm) / (2.0 * eps as f64);
            let err = (num - g as f64).abs() / (1.0 + num.abs());
            worst = worst.max(err);
        }
    }
    assert!(
        worst < 5e-3,
        "{act:?} onehot={onehot}: worst relative error {worst}"
    );
}

#[test]
fn mlp_gradients_relu_dense() {
    gradcheck(Activation::Relu, false);
}
#[test]
fn mlp_gradients_tanh_dense() {
    gradcheck(Activation::Tanh, false);
}
#[test]
fn mlp_gradients_relu_onehot() {
    gradcheck(Activation::Relu, true);
}

#[test]
fn onehot_gather_equals_dense_matmul() {
    let mut rng = Rng::new(3);
    let net = Mlp::new(&[7, 8, 5], Activation::Relu, 1.0, &mut rng);
    let idx = [2usize, 6, 0];
    let x = Mat::from_fn(3, 7, |i, j| if idx[i] == j { 1.0 } else { 0.0 });
    let (mut c1, mut c2) = (MlpCache::default(), MlpCache::default());
    let a = net.forward(Input::OneHot(&idx), &mut c1).clone();
    let b = net.forward(Input::Dense(&x), &mut c2).clone();
    assert!((a - b).abs().max() < 1e-6);
}

#[test]
fn policy_gradient_entropy_loss_gradient() {
    let mut rng = Rng::new(11);
    let (b, k) = (5, 5);
    let logits = Mat::from_fn(b, k, |_, _| rng.normal() as F);
    let actions = [0usize, 4, 2, 2, 1];
    let weights: Vec<F> = (0..b).map(|_| rng.normal() as F).collect();
    let beta = 0.1;
    let value = |z: &Mat| -> f64 {
        let mut lp = Mat::zeros(0, 0);
        log_softmax(z, &mut lp);
        let mut d = Mat::zeros(0, 0);
        let (l, h) = pg_entropy_grad(&lp, &actions, &weights, beta, &mut d);
        (l - beta * h) as f64
    };
    let mut lp = Mat::zeros(0, 0);
    log_softmax(&logits, &mut lp);
    let mut d = Mat::zeros(0, 0);
    pg_entropy_grad(&lp, &actions, &weights, beta, &mut d);
    let eps = 1e-3;
    for i in 0..b {
        for j in 0..k {
            let mut zp = logits.clone();
            zp[(i, j)] += eps;
            let mut zm = logits.clone();
            zm[(i, j)] -= eps;
            let num = (value(&zp) - value(&zm)) / (2.0 * eps as f64);
            assert!(
                (num - d[(i, j)] as f64).abs() < 1e-3,
                "({i},{j}): {num} vs {}",
                d[(i, j)]
            );
        }
    }
}

#[test]
fn adam_minimises_a_quadratic() {
    // f(p) = Σ (p − t)², from 0.
    let target = Mat::from_row_slice(1, 4, &[1.0, -2.0, 0.5, 3.0]);
    let mut p = Mat::zeros(1, 4);
    let mut g = Mat::zeros(1, 4);
    let mut opt = Adam::new(0.05);
    for _ in 0..2000 {
        g = (&p - &target) * 2.0;
        opt.step(&mut [(&mut p, &mut g)]);
    }
    let _ = g;
    assert!((&p - &target).abs().max() < 1e-3, "{p}");
}

#[test]
fn grad_clipping_caps_the_global_norm() {
    let mut a = Mat::from_row_slice(1, 2, &[3.0, 0.0]);
    let mut b = Mat::from_row_slice(1, 1, &[4.0]);
    let n = clip_grad_norm(&mut [&mut a, &mut b], 0.5);
    assert!((n - 5.0).abs() < 1e-6);
    let after = (a.norm_squared() + b.norm_squared()).sqrt();
    assert!((after - 0.5).abs() < 1e-6);
}

#[test]
fn export_import_round_trip_and_shape_mismatch() {
    let mut rng = Rng::new(1);
    let a = Mlp::new(&[10, 16, 5], Activation::Relu, 0.01, &mut rng);
    let mut b = Mlp::new(&[10, 16, 5], Activation::Relu, 0.01, &mut Rng::new(2));
    let p = a.export();
    b.import(&p).unwrap();
    let q = b.export();
    assert_eq!(
        p.data.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
        q.data.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
    );
    assert_eq!(p.checksum(), q.checksum());
    let mut c = Mlp::new(&[10, 17, 5], Activation::Relu, 0.01, &mut rng);
    let e = c.import(&p).unwrap_err();
    assert!(e.to_string().contains("10x16"), "{e}");
    let mut truncated = p.clone();
    truncated.data.pop();
    assert!(b.import(&truncated).is_err());
}

#[test]
fn rng_is_deterministic() {
    let mut a = Rng::new(42);
    let mut b = Rng::new(42);
    for _ in 0..100 {
        assert_eq!(a.next_u64(), b.next_u64());
    }
    // Pinned to the published algorithms (Vigna's SplitMix64 seeding
    // xoshiro256**), written out here independently of the crate: every
    // recorded result depends on this stream.
    struct Reference([u64; 4]);
    impl Reference {
        fn new(seed: u64) -> Reference {
            let mut z = seed;
            let mut next = || {
                z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
                let mut x = z;
                x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
                x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
                x ^ (x >> 31)
            };
            Reference([next(), next(), next(), next()])
        }
        fn next(&mut self) -> u64 {
            let s = &mut self.0;
            let r = s[1].wrapping_mul(5).rotate_left(7).wrapping_mul(9);
            let t = s[1] << 17;
            s[2] ^= s[0];
            s[3] ^= s[1];
            s[1] ^= s[2];
            s[0] ^= s[3];
            s[2] ^= t;
            s[3] = s[3].rotate_left(45);
            r
        }
    }
    for seed in [0, 1, 42, u64::MAX] {
        let (mut ours, mut reference) = (Rng::new(seed), Reference::new(seed));
        for _ in 0..1000 {
            assert_eq!(ours.next_u64(), reference.next());
        }
    }
    // SplitMix64's published first output for seed 0.
    assert_eq!(Reference::new(0).0[0], 0xE220_A839_7B1D_CDAF);
    // Streams: the 0th is the generator itself, the others differ.
    let root = Rng::new(9);
    assert_eq!(root.stream(0).next_u64(), root.clone().next_u64());
    let firsts: Vec<u64> = (0..4).map(|k| root.stream(k).next_u64()).collect();
    for i in 0..4 {
        for j in 0..i {
            assert_ne!(firsts[i], firsts[j]);
        }
    }
    let mut r = Rng::new(5);
    let n = 100_000;
    let ones = (0..n).filter(|_| r.categorical(&[0.25, 0.75]) == 1).count();
    assert!((ones as f64 / n as f64 - 0.75).abs() < 0.01);
}

#[test]
fn conv2d_gradients_and_shape() {
    use empower::nn::conv::Conv2d;
    let mut rng = Rng::new(21);
    let (c, h, w) = (2, 7, 6);
    let mut conv = Conv2d::new(c, h, w, 3, 3, 2, &mut rng);
    assert_eq!((conv.out_h(), conv.out_w()), (3, 2));
    conv.b.iter_mut().for_each(|b| *b = rng.normal() as F);
    let batch = 2;
    let x = Mat::from_fn(batch, c * h * w, |_, _| rng.normal() as F);
    let cvec = Mat::from_fn(batch, conv.out_features(), |_, _| rng.normal() as F);
    // Against a direct (naive) convolution.
    let mut out = Mat::zeros(0, 0);
    conv.forward(&x, &mut out);
    for n in 0..batch {
        for oc in 0..3 {
            for oy in 0..3 {
                for ox in 0..2 {
                    let mut s = conv.b[(0, oc)];
                    for ci in 0..c {
                        for ky in 0..3 {
                            for kx in 0..3 {
                                s += conv.w[((ci * 3 + ky) * 3 + kx, oc)]
                                    * x[(n, (ci * h + oy * 2 + ky) * w + ox * 2 + kx)];
                            }
                        }
                    }
                    assert!((out[(n, oc * 6 + oy * 2 + ox)] - s).abs() < 1e-4);
                }
            }
        }
    }
    let loss = |conv: &mut Conv2d, x: &Mat| -> f64 {
        let mut o = Mat::zeros(0, 0);
        conv.forward(x, &mut o);
        o.iter()
            .zip(cvec.iter())
            .map(|(a, b)| (*a as f64) * (*b as f64))
            .sum()
    };
    conv.zero_grad();
    conv.forward(&x, &mut out);
    let mut dx = Mat::zeros(0, 0);
    conv.backward(&cvec, Some(&mut dx));
    let eps = 1e-2f32;
    let (gw, gb) = (conv.gw.clone(), conv.gb.clone());
    for k in 0..conv.w.len() {
        let o = conv.w.as_slice()[k];
        conv.w.as_mut_slice()[k] = o + eps;
        let lp = loss(&mut conv, &x);
        conv.w.as_mut_slice()[k] = o - eps;
        let lm = loss(&mut conv, &x);
        conv.w.as_mut_slice()[k] = o;
        let num = (lp - lm) / (2.0 * eps as f64);
        assert!(
            (num - gw.as_slice()[k] as f64).abs() < 1e-2 * (1.0 + num.abs()),
            "w {k}: {num} vs {}",
            gw.as_slice()[k]
        );
    }
    for k in 0..3 {
        let o = conv.b[(0, k)];
        conv.b[(0, k)] = o + eps;
        let lp = loss(&mut conv, &x);
        conv.b[(0, k)] = o - eps;
        let lm = loss(&mut conv, &x);
        conv.b[(0, k)] = o;
        assert!(((lp - lm) / (2.0 * eps as f64) - gb[(0, k)] as f64).abs() < 1e-2);
    }
    let mut xp = x.clone();
    for k in (0..x.len()).step_by(5) {
        let o = x.as_slice()[k];
        xp.as_mut_slice()[k] = o + eps;
        let lp = loss(&mut conv, &xp);
        xp.as_mut_slice()[k] = o - eps;
        let lm = loss(&mut conv, &xp);
        xp.as_mut_slice()[k] = o;
        let num = (lp - lm) / (2.0 * eps as f64);
        assert!(
            (num - dx.as_slice()[k] as f64).abs() < 1e-2 * (1.0 + num.abs()),
            "x {k}: {num} vs {}",
            dx.as_slice()[k]
        );
    }
}

#[test]
fn cnn_gradients_and_nature_shapes() {
    use empower::nn::cnn::{nature_layers, CnnNet};
    // Shape mapping: 84 px is the Nature network (7×7×64 features).
    let l = nature_layers(84, 84).unwrap();
    let net = CnnNet::new((3, 84, 84), &l, &[512], 5, 0.01, &mut Rng::new(1));
    assert_eq!(net.head.inputs(), 7 * 7 * 64);
    let net = CnnNet::new(
        (3, 33, 33),
        &nature_layers(33, 33).unwrap(),
        &[512],
        5,
        0.01,
        &mut Rng::new(1),
    );
    assert_eq!(net.head.inputs(), 5 * 5 * 64);
    // Every size from 7 px up gets a stack that fits.
    for m in 7..100 {
        let l = nature_layers(m, m + 3).unwrap();
        let net = CnnNet::new((3, m, m + 3), &l, &[8], 5, 0.01, &mut Rng::new(1));
        assert!(net.head.inputs() >= 64, "{m} px");
    }
    assert!(nature_layers(6, 40).is_none());
    // Finite differences on a small network.
    let mut rng = Rng::new(5);
    let (c, h, w) = (2, 8, 8);
    let mut net = CnnNet::new((c, h, w), &[(3, 3, 2), (2, 2, 1)], &[4], 3, 1.0, &mut rng);
    let x = Mat::from_fn(2, c * h * w, |_, _| rng.normal() as F);
    let cv = Mat::from_fn(2, 3, |_, _| rng.normal() as F);
    let loss = |net: &mut CnnNet| -> f64 {
        net.forward(&x)
            .iter()
            .zip(cv.iter())
            .map(|(a, b)| (*a as f64) * (*b as f64))
            .sum()
    };
    net.zero_grad();
    net.forward(&x);
    net.backward(&x, &cv);
    let analytic: Vec<Vec<F>> = net
        .params_mut()
        .iter()
        .map(|(_, g)| g.as_slice().to_vec())
        .collect();
    let eps = 3e-3f32;
    let mut worst = 0.0f64;
    for (pi, grads) in analytic.iter().enumerate() {
        for (k, &g) in grads.iter().enumerate() {
            let o = net.params_mut()[pi].0.as_slice()[k];
            net.params_mut()[pi].0.as_mut_slice()[k] = o + eps;
            let lp = loss(&mut net);
            net.params_mut()[pi].0.as_mut_slice()[k] = o - eps;
            let lm = loss(&mut net);
            net.params_mut()[pi].0.as_mut_slice()[k] = o;
            let num = (lp - lm) / (2.0 * eps as f64);
            worst = worst.max((num - g as f64).abs() / (1.0 + num.abs()));
        }
    }
    assert!(worst < 2e-2, "worst relative error {worst}");
}

/// The one-hot net (lazy rows, sparse kernels, gradients summed
/// by state) against the batch Mlp, whose backward is checked against
/// finite differences: same outputs and same parameter gradients, for
/// ReLU and tanh, with 0, 1 and 3 hidden layers (widths that exercise the
/// kernels' 64-, 8- and 1-column paths), on a batch with repeated states.
#[test]
fn onehot_net_matches_the_batch_mlp() {
    use empower::nn::categorical::log_softmax;
    use empower::nn::{Activation, Head, Input, Mat, MlpCache, OneHotNet, Rng};
    let n_states = 37;
    let all: Vec<usize> = (0..n_states).collect();
    let states: Vec<usize> = (0..90).map(|i| (i * 17 + i / 7) % n_states).collect();
    for act in [Activation::Relu, Activation::Tanh] {
        for hidden in [vec![], vec![72], vec![130, 64, 9]] {
            for outputs in [5usize, 1] {
                let head = if outputs == 5 {
                    Head::Softmax
                } else {
                    Head::Linear
                };
                let mut net =
                    OneHotNet::new(n_states, &hidden, outputs, head, act, 0.5, &mut Rng::new(3));
                // Non-zero biases so that every term is exercised.
                let mut mlp = net.to_mlp();
                for l in &mut mlp.layers {
                    l.b.iter_mut()
                        .enumerate()
                        .for_each(|(j, b)| *b = 0.1 * ((j % 5) as f32 - 2.0));
                }
                net.load_mlp(&mlp).unwrap();
                let mut cache = MlpCache::default();
                let want = mlp.forward(Input::OneHot(&states), &mut cache).clone();
                let tol = |a: f32, b: f32| (a - b).abs() <= 1e-4 * (1.0 + b.abs());
                let got = if outputs == 5 {
                    let mut lp = Mat::zeros(0, 0);
                    log_softmax(&want, &mut lp);
                    let g = net.log_probs_of(&states);
                    assert!(
                        g.iter().zip(lp.iter()).all(|(&a, &b)| tol(a, b)),
                        "{act:?} {hidden:?}"
                    );
                    for (i, p) in net.probs::<5>(&states).iter().enumerate() {
                        for (j, &p) in p.iter().enumerate() {
                            assert!(tol(p, lp[(i, j)].exp()), "{act:?} {hidden:?} probs");
                        }
                    }
                    net.outputs_of(&all)
                } else {
                    let v = net.values(&states);
                    assert!(v.iter().zip(want.iter()).all(|(&a, &b)| tol(a, b)));
                    net.outputs_of(&all)
                };
                for (i, &s) in states.iter().enumerate() {
                    for j in 0..outputs {
                        assert!(tol(got[(s, j)], want[(i, j)]), "{act:?} {hidden:?} output");
                    }
                }
                // A second, smaller batch: the backward's reused buffers
                // must not leak the first one's values.
                for batch in [&states[..], &states[7..30]] {
                    let dout = Mat::from_fn(batch.len(), outputs, |i, j| {
                        ((i * 31 + j * 7) % 11) as f32 / 11.0 - 0.5
                    });
                    mlp.zero_grad();
                    mlp.forward(Input::OneHot(batch), &mut cache);
                    mlp.backward(Input::OneHot(batch), &mut cache, &dout);
                    net.backward(batch, &dout);
                    let got = net.to_mlp();
                    for (l, (a, b)) in got.layers.iter().zip(&mlp.layers).enumerate() {
                        let scale = b.gw.iter().fold(0f32, |m, v| m.max(v.abs())).max(1e-3);
                        for (x, y) in
                            a.gw.iter()
                                .zip(b.gw.iter())
                                .chain(a.gb.iter().zip(b.gb.iter()))
                        {
                            assert!(
                                (x - y).abs() <= 1e-4 * scale,
                                "{act:?} {hidden:?} batch {} layer {l}: {x} vs {y}",
                                batch.len()
                            );
                        }
                    }
                }
            }
        }
    }
}

/// OneHotNet's direct wire export/import (blocked transposes of its stored
/// layout) agree bit for bit with the plain Mlp's, and a shape mismatch is
/// refused without touching the weights.
#[test]
fn onehot_net_wire_format_is_the_mlps() {
    use empower::nn::{Activation, Head, OneHotNet, Rng};
    // Sizes that are not multiples of the transpose block.
    let mut a = OneHotNet::new(
        37,
        &[20, 33],
        5,
        Head::Softmax,
        Activation::Relu,
        0.5,
        &mut Rng::new(4),
    );
    let p = a.export();
    let q = a.to_mlp().export();
    assert_eq!(p.shapes, q.shapes);
    assert!(p
        .data
        .iter()
        .zip(&q.data)
        .all(|(x, y)| x.to_bits() == y.to_bits()));
    let mut b = OneHotNet::new(
        37,
        &[20, 33],
        5,
        Head::Softmax,
        Activation::Relu,
        0.5,
        &mut Rng::new(5),
    );
    assert_ne!(b.export().data, p.data);
    b.import(&p).unwrap();
    assert_eq!(b.export().data, p.data);
    assert_eq!(b.probs::<5>(&[0, 36]), a.probs::<5>(&[0, 36]));
    let mut c = OneHotNet::new(
        37,
        &[20, 32],
        5,
        Head::Softmax,
        Activation::Relu,
        0.5,
        &mut Rng::new(6),
    );
    let before = c.export();
    let err = c.import(&p).unwrap_err().to_string();
    assert!(err.contains("32") && err.contains("33"), "{err}");
    assert_eq!(c.export().data, before.data);
}

/// The stored layout (`rows-v1`, what a learner sends its workers) is the
/// Mlp's weights with the first and hidden weight tensors transposed
/// (checked against nalgebra's own transpose); it converts back to the
/// Mlp layout bit for bit, and a one-hot net, a plain Mlp and a net of
/// other sizes import it as they import the Mlp layout.
#[test]
fn onehot_net_sends_its_stored_layout() {
    use empower::nn::{Activation, Head, Layout, OneHotNet, Params, Rng};
    let bits = |v: &[F]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    let net = |hidden: &[usize], seed| {
        OneHotNet::new(
            37,
            hidden,
            5,
            Head::Softmax,
            Activation::Relu,
            0.5,
            &mut Rng::new(seed),
        )
    };
    for hidden in [&[20, 33][..], &[]] {
        let mut a = net(hidden, 4);
        let s = a.export_stored();
        assert_eq!(s.layout, Layout::Rows);
        let mlp = a.to_mlp();
        let n = mlp.layers.len();
        let mut want = Vec::new();
        let mut shapes = Vec::new();
        for (l, lin) in mlp.layers.iter().enumerate() {
            let w = if l == 0 || l + 1 < n {
                lin.w.transpose()
            } else {
                lin.w.clone()
            };
            shapes.push(w.shape());
            shapes.push(lin.b.shape());
            want.extend_from_slice(w.as_slice());
            want.extend_from_slice(lin.b.as_slice());
        }
        assert_eq!(s.shapes.0, shapes);
        assert_eq!(bits(&s.data), bits(&want));
        let back = s.to_mlp_layout().unwrap();
        assert_eq!(back.layout, Layout::Mlp);
        assert_eq!(back.shapes, a.export().shapes);
        assert_eq!(bits(&back.data), bits(&a.export().data));

        let mut b = net(hidden, 5);
        assert_ne!(bits(&b.export().data), bits(&a.export().data));
        b.import(&s).unwrap();
        assert_eq!(bits(&b.export().data), bits(&a.export().data));
        assert_eq!(b.probs::<5>(&[0, 36]), a.probs::<5>(&[0, 36]));
        let mut m = net(hidden, 6).to_mlp();
        m.import(&s).unwrap();
        assert_eq!(bits(&m.export().data), bits(&a.export().data));
    }
    // Other sizes: refused, nothing written.
    let s = net(&[20, 33], 4).export_stored();
    let mut c = net(&[20, 32], 7);
    let before = c.export();
    let err = c.import(&s).unwrap_err().to_string();
    assert!(err.contains("32") && err.contains("33"), "{err}");
    assert_eq!(c.export().data, before.data);
    // Not whole layers: no conversion, no panic.
    let odd = Params {
        shapes: empower::nn::Shapes(vec![(2, 3)]),
        data: vec![0.0; 6],
        layout: Layout::Rows,
    };
    assert!(odd.to_mlp_layout().is_err());
    let mut m = Mlp::new(&[3, 2], Activation::Relu, 1.0, &mut Rng::new(1));
    assert!(m.import(&odd).is_err());
}

/// An actor holding a learner's exported weights computes, while acting,
/// exactly the learner's rows (bit for bit), so a learner that takes them
/// instead of computing them updates to the same weights; rows of other
/// weights, or altered in one bit, are refused and nothing is taken.
#[test]
fn onehot_net_takes_rows_of_the_same_weights_only() {
    use empower::nn::{Activation, Adam, Head, Mat, OneHotNet, Rng, RowsError};
    let net = |seed| {
        OneHotNet::new(
            37,
            &[20, 33],
            5,
            Head::Softmax,
            Activation::Relu,
            0.5,
            &mut Rng::new(seed),
        )
    };
    let learner = net(4);
    let mut actor = net(5);
    actor.import(&learner.export()).unwrap();
    // A batch with repeats; the actor acts on it.
    let obs: Vec<usize> = (0..60).map(|i| (i * 7) % 29).collect();
    let mut distinct = obs.clone();
    distinct.sort_unstable();
    distinct.dedup();
    assert!(distinct.len() < obs.len() && distinct.len() < 37);
    actor.probs::<5>(&obs);
    let rows = actor.cached_rows(&distinct).unwrap();
    assert_eq!(rows.len(), distinct.len() * actor.row_len());
    let unvisited = (0..37).find(|s| !distinct.contains(s)).unwrap();
    assert!(actor.cached_rows(&[unvisited]).is_none());
    // The learner's own rows are the actor's, bit for bit.
    let mut own = learner.clone();
    own.prefetch(&distinct);
    let mine = own.cached_rows(&distinct).unwrap();
    assert!(mine
        .iter()
        .zip(&rows)
        .all(|(a, b)| a.to_bits() == b.to_bits()));
    // Taking them changes nothing in the update.
    let dout = Mat::from_fn(obs.len(), 5, |i, j| ((i * 3 + j) % 7) as f32 / 7.0 - 0.4);
    let mut taker = learner.clone();
    assert_eq!(taker.adopt_rows(&distinct, &rows, 2), Ok(distinct.len()));
    for n in [&mut own, &mut taker] {
        n.backward(&obs, &dout);
        n.step(&mut Adam::new(0.01), None);
    }
    let (a, b) = (own.export().data, taker.export().data);
    assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()));
    // Rows of other weights, or with one bit flipped in the checked row.
    let mut other = net(6);
    other.probs::<5>(&obs);
    let foreign = other.cached_rows(&distinct).unwrap();
    let mut flipped = rows.clone();
    let at = 2 * actor.row_len() + 3;
    flipped[at] = f32::from_bits(flipped[at].to_bits() ^ 1);
    for (what, bad) in [("other weights", &foreign), ("one bit", &flipped)] {
        let mut l = learner.clone();
        assert_eq!(
            l.adopt_rows(&distinct, bad, 2),
            Err(RowsError::Mismatch { state: distinct[2] }),
            "{what}"
        );
        assert!(
            l.cached_rows(&distinct[..1]).is_none(),
            "{what}: a row was taken"
        );
    }
    let mut l = learner.clone();
    assert!(matches!(
        l.adopt_rows(&distinct, &rows[1..], 0),
        Err(RowsError::Length { .. })
    ));
    let mut bad_state = distinct.clone();
    bad_state[0] = 37;
    assert_eq!(
        l.adopt_rows(&bad_state, &rows, 1),
        Err(RowsError::State { state: 37, n: 37 })
    );
}

/// Changing weights through any door marks the row cache stale: after
/// `update_weights`, `step` and `import`, every output equals a fresh
/// evaluation of the same weights by the batch MLP (a stale row would keep
/// the old value).
#[test]
fn onehot_net_cache_follows_every_weight_change() {
    use empower::nn::{Activation, Adam, Head, Input, Mat, MlpCache, OneHotNet, Rng};
    let states: Vec<usize> = (0..20).collect();
    let mut net = OneHotNet::new(
        20,
        &[16],
        5,
        Head::Softmax,
        Activation::Tanh,
        1.0,
        &mut Rng::new(8),
    );
    let check = |net: &mut OneHotNet, what: &str| {
        let got = net.outputs_of(&states);
        let mlp = net.to_mlp();
        let want = mlp
            .forward(Input::OneHot(&states), &mut MlpCache::default())
            .clone();
        let d = got.iter().zip(want.iter()).map(|(a, b)| (a - b).abs());
        assert!(d.fold(0f32, f32::max) < 1e-5, "{what}: a stale row");
    };
    check(&mut net, "fresh");
    net.update_weights(|p| p.into_iter().for_each(|(w, _)| w.add_scalar_mut(0.25)));
    check(&mut net, "update_weights");
    let dout = Mat::from_fn(20, 5, |i, j| (i + j) as f32 / 10.0);
    net.backward(&states, &dout);
    net.step(&mut Adam::new(0.1), None);
    check(&mut net, "step");
    let other = OneHotNet::new(
        20,
        &[16],
        5,
        Head::Softmax,
        Activation::Tanh,
        1.0,
        &mut Rng::new(9),
    );
    net.import(&other.export()).unwrap();
    check(&mut net, "import");
}

/// A fresh output layer on a trained torso: every value of the first
/// layers comes from one network, every value of the last weight and bias
/// from the other; different shapes are refused.
#[test]
fn params_take_another_networks_output_layer() {
    use empower::nn::{Params, Shapes};
    let shapes = Shapes(vec![(3, 2), (1, 2), (2, 5), (1, 5)]);
    let n = shapes.len();
    let a = Params {
        shapes: shapes.clone(),
        data: (0..n).map(|i| i as f32).collect(),
        layout: empower::nn::Layout::Mlp,
    };
    let b = Params {
        shapes: shapes.clone(),
        data: (0..n).map(|i| -(i as f32)).collect(),
        layout: empower::nn::Layout::Mlp,
    };
    let c = a.with_output_layer_of(&b).unwrap();
    assert_eq!(c.shapes, shapes);
    let torso = 3 * 2 + 2;
    assert_eq!(&c.data[..torso], &a.data[..torso]);
    assert_eq!(&c.data[torso..], &b.data[torso..]);
    let other = Params {
        shapes: Shapes(vec![(3, 2), (1, 2), (2, 4), (1, 4)]),
        data: vec![0.0; 16],
        layout: empower::nn::Layout::Mlp,
    };
    assert!(a.with_output_layer_of(&other).is_none());
}

/// Shrink-and-perturb: every value is `keep · a + (1 − keep) · b` (with
/// `keep` = 0.25 and these integers, exact in f32); other shapes refused.
#[test]
fn params_shrink_towards_a_fresh_network() {
    use empower::nn::{Params, Shapes};
    let shapes = Shapes(vec![(2, 3), (1, 3)]);
    let a = Params {
        shapes: shapes.clone(),
        data: vec![4.0, 8.0, -4.0, 0.0, 12.0, 40.0, 1.0, 2.0, 3.0],
        layout: empower::nn::Layout::Mlp,
    };
    let b = Params {
        shapes: shapes.clone(),
        data: vec![0.0, 4.0, 4.0, -8.0, 0.0, 0.0, 1.0, 6.0, -1.0],
        layout: empower::nn::Layout::Mlp,
    };
    let c = a.shrunk_towards(&b, 0.25).unwrap();
    assert_eq!(c.shapes, shapes);
    assert_eq!(c.data, [1.0, 5.0, 2.0, -6.0, 3.0, 10.0, 1.0, 5.0, 0.0]);
    let other = Params {
        shapes: Shapes(vec![(3, 2), (1, 3)]),
        data: vec![0.0; 9],
        layout: empower::nn::Layout::Mlp,
    };
    assert!(a.shrunk_towards(&other, 0.5).is_none());
}
