//! Times `estimate_into` on paper-sim in pure Rust (no Python), for profiling the core:
//! `cargo run --release -p sandlash-core --example time_filters [steps]`.
//! The benchmark users see is benchmarks/bench_filters.py (through the Python API).

use sandlash_core::{estimate_into, particle_estimate_into, Backlash, EstimateOut, Method, Model, ModelSpec, ParticleConfig, ParticleMethod};
use std::time::Instant;

fn main() {
    let n_steps: usize = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(1_000_000);
    let mut q = [0.0; 16];
    for i in 0..4 {
        q[i * 4 + i] = 0.005;
    }
    let m = Model::new(&ModelSpec {
        n1: 2,
        n2: 2,
        p: 1,
        p1: 0,
        a11: &[0.25, 0.0, 0.1, 0.75],
        b11: &[0.05, 0.0],
        c1: &[0.4, 0.5],
        backlash: Backlash { m1: 0.8, m2: 1.0, d1: 0.01, d2: 0.03, v0: 0.0 },
        a22: &[0.5, 0.0, 0.3, 0.4],
        b22: &[0.9, 0.0],
        cy1: &[],
        c2: &[0.3, 0.2],
        offset: &[0.0],
        q: &q,
        r: &[0.0002],
    })
    .unwrap();
    let u: Vec<f64> = (0..n_steps).map(|k| 5.0 * (0.05 * k as f64).sin()).collect();
    // a noise-free-ish output: enough for timing
    let y: Vec<f64> = (0..n_steps).map(|k| 0.3 * (0.05 * k as f64 - 0.5).sin()).collect();
    let x0 = [0.5; 4];
    let mut p0 = [0.0; 16];
    for i in 0..4 {
        p0[i * 4 + i] = 1e6;
    }
    let (n, p) = (4, 1);
    let mut x = vec![0.0; n_steps * n];
    let mut cov = vec![0.0; n_steps * n * n];
    let mut zone = vec![0u8; n_steps];
    let mut v = vec![0.0; n_steps];
    let mut upd = vec![0u8; n_steps];
    let mut inn = vec![0.0; n_steps * p];
    let mut s = vec![0.0; n_steps * p * p];
    for method in [Method::Mkf, Method::Skf, Method::Kf, Method::Ukf] {
        let mut best = f64::INFINITY;
        for _ in 0..5 {
            let t0 = Instant::now();
            let out = EstimateOut { x: &mut x, p: &mut cov, zone: &mut zone, v: &mut v, updated: &mut upd, innovation: &mut inn, innovation_cov: &mut s };
            estimate_into(&m, method, &u, &y, &x0, &p0, out).unwrap();
            best = best.min(t0.elapsed().as_secs_f64());
        }
        println!("{method:?}: {:.1} ns/step (core only, buffers preallocated)", best / n_steps as f64 * 1e9);
    }
    // the particle filters on a shorter record (their step costs microseconds)
    let pn = (n_steps / 100).max(2);
    let mut lq = [0.0; 16];
    let mut l0 = [0.0; 16];
    for i in 0..4 {
        lq[i * 4 + i] = 0.005f64.sqrt();
        l0[i * 4 + i] = 1.0;
    }
    let mut ess = vec![0.0; pn];
    for (method, particles) in [(ParticleMethod::Pf, 1000), (ParticleMethod::Rbpf, 200)] {
        let cfg = ParticleConfig { method, particles, seed: 1, ess_threshold: 0.5, x0: &x0, l0: &l0, lq: &lq };
        let mut best = f64::INFINITY;
        for _ in 0..3 {
            let t0 = Instant::now();
            let out = EstimateOut {
                x: &mut x[..pn * n],
                p: &mut cov[..pn * n * n],
                zone: &mut zone[..pn],
                v: &mut v[..pn],
                updated: &mut upd[..pn],
                innovation: &mut inn[..pn * p],
                innovation_cov: &mut s[..pn * p * p],
            };
            particle_estimate_into(&m, &cfg, &u[..pn], &y[..pn], out, &mut ess).unwrap();
            best = best.min(t0.elapsed().as_secs_f64());
        }
        println!("{method:?} ({particles} particles): {:.2} us/step", best / pn as f64 * 1e6);
    }
}
