//! Property tests of the core's entry points (issue 10, item 13): for any f64 input --
//! NaN, infinities, subnormals, huge and negative numbers, wrong lengths, zero
//! dimensions -- model construction, the backlash, simulate and every filter's step
//! return an error or a finite result, and never panic. Few cases per property, so
//! that `cargo test` stays fast; the seeds are proptest's own (failures are persisted
//! as regressions next to this file).

use proptest::prelude::*;
use std::vec::Vec;

use crate::{
    estimate_into, simulate_into, Backlash, EstimateOut, Estimator, FilterState, Method, Model, ModelSpec,
    ParticleConfig, ParticleFilter, ParticleMethod, SimulateOut, TrackConfig, Tracker,
};

/// Any f64, with the awkward ones over-represented.
fn wild() -> impl Strategy<Value = f64> {
    prop_oneof![
        3 => -2.0f64..2.0,
        1 => any::<f64>(),
        1 => prop_oneof![
            Just(f64::NAN),
            Just(f64::INFINITY),
            Just(f64::NEG_INFINITY),
            Just(0.0),
            Just(-0.0),
            Just(f64::MIN_POSITIVE / 4.0),
            Just(1e308),
            Just(-1e308),
            Just(1e-300),
            Just(-1.0),
        ],
    ]
}

fn vec_of(len: impl Into<prop::collection::SizeRange>) -> impl Strategy<Value = Vec<f64>> {
    prop::collection::vec(wild(), len)
}

/// A spec whose arrays may have the wrong lengths and any values.
#[derive(Debug, Clone)]
struct WildSpec {
    n1: usize,
    n2: usize,
    p: usize,
    p1: usize,
    arrays: [Vec<f64>; 10],
    backlash: [f64; 5],
}

fn wild_spec() -> impl Strategy<Value = WildSpec> {
    (0usize..4, 0usize..4, 0usize..3, 0usize..4, prop::array::uniform10(vec_of(0..17)), prop::array::uniform5(wild()))
        .prop_map(|(n1, n2, p, p1, arrays, backlash)| WildSpec { n1, n2, p, p1, arrays, backlash })
}

impl WildSpec {
    fn build(&self) -> Result<Model, crate::Error> {
        let a = &self.arrays;
        let [m1, m2, d1, d2, v0] = self.backlash;
        Model::new(&ModelSpec {
            n1: self.n1,
            n2: self.n2,
            p: self.p,
            p1: self.p1,
            a11: &a[0],
            b11: &a[1],
            c1: &a[2],
            backlash: Backlash { m1, m2, d1, d2, v0 },
            a22: &a[3],
            b22: &a[4],
            cy1: &a[8],
            c2: &a[5],
            offset: &a[9],
            q: &a[6],
            r: &a[7],
        })
    }
}

/// A valid model of orders (n1, n2), p outputs of which p1 over L1, whose entries
/// (and output offsets) come from `vals` (any finite numbers, possibly huge or tiny),
/// with a diagonal Q >= 0 and R > 0.
#[allow(clippy::too_many_arguments)]
fn model_from(n1: usize, n2: usize, p: usize, p1: usize, vals: &[f64], q: f64, r: f64, bl: [f64; 4]) -> Option<Model> {
    let n = n1 + n2;
    let mut it = vals.iter().copied().cycle();
    let mut take = |k: usize| -> Vec<f64> { (0..k).map(|_| it.next().unwrap_or(0.5)).collect() };
    let (a11, b11, c1, a22, b22, c2) = (take(n1 * n1), take(n1), take(n1), take(n2 * n2), take(n2), take((p - p1) * n2));
    let (cy1, offset) = (take(p1 * n1), take(p));
    let mut qm = std::vec![0.0; n * n];
    for i in 0..n {
        qm[i * n + i] = q;
    }
    let mut rm = std::vec![0.0; p * p];
    for i in 0..p {
        rm[i * p + i] = r;
    }
    Model::new(&ModelSpec {
        n1,
        n2,
        p,
        p1,
        a11: &a11,
        b11: &b11,
        c1: &c1,
        backlash: Backlash { m1: bl[0], m2: bl[1], d1: bl[2], d2: bl[3], v0: 0.0 },
        a22: &a22,
        b22: &b22,
        cy1: &cy1,
        c2: &c2,
        offset: &offset,
        q: &qm,
        r: &rm,
    })
    .ok()
}

/// Runs `body` on a thread with a 64 MiB stack: in a debug build the filters' steps,
/// with their fixed-size buffers and one inlined copy per state dimension, need more
/// than the 2 MiB of a test thread (a release build does not).
fn big_stack(body: impl FnOnce() -> Result<(), TestCaseError> + Send + 'static) -> Result<(), TestCaseError> {
    std::thread::Builder::new().stack_size(64 << 20).spawn(body).expect("a test thread").join().expect("no panic")
}

fn finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// What a valid model is made of: orders, entries, Q, R and the backlash.
#[derive(Debug, Clone)]
struct Recipe {
    n1: usize,
    n2: usize,
    p: usize,
    p1: usize,
    vals: Vec<f64>,
    q: f64,
    r: f64,
    bl: [f64; 4],
}

impl Recipe {
    fn model(&self) -> Option<Model> {
        model_from(self.n1, self.n2, self.p, self.p1, &self.vals, self.q, self.r, self.bl)
    }
}

/// Everything a step may be driven with: the recipe of a model (built in the test, as a
/// Model is too large to pass through proptest's layers on a debug stack), a prior of
/// any values and some samples.
fn scenario() -> impl Strategy<Value = (Recipe, Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>)> {
    (1usize..3, 1usize..3, 1usize..3, vec_of(1..12), wild(), prop_oneof![Just(1e-3), wild()],
     prop::array::uniform4(prop_oneof![Just(0.5), wild()]))
        // p1 (0 ..= p L1-side rows) from the entries' count, so that every split occurs
        .prop_map(|(n1, n2, p, vals, q, r, bl)| Recipe { n1, n2, p, p1: vals.len() % (p + 1), vals, q, r, bl })
        .prop_flat_map(|rc| {
            let (n, p) = (rc.n1 + rc.n2, rc.p);
            (Just(rc), vec_of(n), vec_of(n * n), vec_of(8), vec_of(8 * p))
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn model_construction_never_panics(spec in wild_spec()) {
        if let Ok(m) = spec.build() {
            // what it accepted is usable: finite matrices, and the radii computable
            prop_assert!(finite(m.a_kf()) && finite(m.q()) && finite(m.r()) && finite(m.q_factor()));
            let _ = m.spectral_radii();
        }
    }

    #[test]
    fn the_backlash_never_panics(params in prop::array::uniform5(wild()), path in vec_of(1..20)) {
        let [m1, m2, d1, d2, v0] = params;
        if let Ok(b) = Backlash::new(m1, m2, d1, d2, v0) {
            let (mut o_prev, mut v_prev) = (path[0], v0);
            for &o in &path {
                let (v, zone) = b.step(o, o_prev, v_prev);
                prop_assert!((1..=3).contains(&(zone as u8)));
                // a finite input gives a finite output (or an overflow of m (o - d))
                if o.is_finite() && v_prev.is_finite() && (m1 * o).is_finite() && (m2 * o).is_finite() {
                    prop_assert!(!v.is_nan());
                }
                o_prev = o;
                v_prev = v;
            }
        }
    }

    #[test]
    fn the_play_operator_is_the_backlash_on_its_own_paths_and_continuous(
        bl in (0.1f64..3.0, 0.1f64..3.0, 0.0f64..1.0, 0.0f64..1.0), path in prop::collection::vec(-5.0f64..5.0, 1..30),
        dv in -1e-9f64..1e-9, do_ in -1e-9f64..1e-9,
    ) {
        let (m1, m2, d1, d2) = bl;
        let b = Backlash::new(m1, m2, d1, d2, 0.0).unwrap();
        let (mut o_prev, mut v_prev) = (path[0], 0.0);
        for &o in &path {
            let (v, _) = b.step(o, o_prev, v_prev);
            // along a path the backlash produced (its memory inside the band), where the
            // lines do not cross, the play operator gives the backlash's output
            if m1 * (o - d1) <= m2 * (o + d2) && m1 * (o_prev - d1) <= m2 * (o_prev + d2) {
                prop_assert!((b.play(o, v_prev) - v).abs() <= 1e-12 * (1.0 + v.abs()));
            }
            // and it is continuous: a change of 1e-9 moves it by at most (1 + m) 1e-9
            let moved = b.play(o + do_, v_prev + dv);
            prop_assert!((moved - b.play(o, v_prev)).abs() <= (m1.max(m2) + 1.0) * 1e-9 * 1.000001);
            o_prev = o;
            v_prev = v;
        }
    }

    #[test]
    fn simulate_never_panics((rc, x0, _p0, u, r) in scenario(), w in vec_of(0..40)) {
        let Some(m) = rc.model() else { return Ok(()) };
        let (n, p, big_n) = (m.n(), m.p(), u.len());
        let mut w = w;
        w.resize(big_n * n, 0.0);
        let (mut x, mut y, mut xc, mut yc) = (std::vec![0.0; big_n * n], std::vec![0.0; big_n * p],
                                              std::vec![0.0; big_n * n], std::vec![0.0; big_n * p]);
        let (mut o, mut v, mut zone) = (std::vec![0.0; big_n], std::vec![0.0; big_n], std::vec![0u8; big_n]);
        let out = SimulateOut { x: &mut x, y: &mut y, x_clean: &mut xc, y_clean: &mut yc, o: &mut o, v: &mut v,
                                zone: &mut zone };
        if simulate_into(&m, &u, &x0, &w, &r, out).is_ok() {
            prop_assert!(finite(&x) && finite(&y) && finite(&xc) && finite(&yc));
        }
    }

    #[test]
    fn every_deterministic_filter_step_errs_or_stays_finite((rc, x0, p0, u, y) in scenario()) {
        big_stack(move || deterministic(rc, x0, p0, u, y))?;
    }

    #[test]
    fn particle_filters_and_the_tracker_err_or_stay_finite((rc, x0, p0, u, y) in scenario(),
                                                             theta in prop::array::uniform3(wild()),
                                                             q_theta in prop::array::uniform3(wild())) {
        big_stack(move || particles_and_tracker(rc, x0, p0, u, y, theta, q_theta))?;
    }
}

fn deterministic(rc: Recipe, x0: Vec<f64>, p0: Vec<f64>, u: Vec<f64>, y: Vec<f64>) -> Result<(), TestCaseError> {
        let Some(m) = rc.model() else { return Ok(()) };
        let (n, p) = (m.n(), m.p());
        for method in [Method::Mkf, Method::Skf, Method::Kf, Method::Ukf] {
            let Ok(mut f) = Estimator::new(&m, method, &x0, &p0) else { continue };
            let mut cov = std::vec![0.0; n * n];
            for k in 0..u.len() {
                match f.step(&m, u[k], &y[k * p..(k + 1) * p]) {
                    Ok(_) => {
                        f.cov_into(&mut cov);
                        prop_assert!(finite(f.x()) && finite(&cov), "{method:?} step {k}");
                    }
                    Err(_) => break,
                }
            }
            // the batch run over the same data says the same
            let big_n = u.len();
            let (mut xs, mut ps) = (std::vec![0.0; big_n * n], std::vec![0.0; big_n * n * n]);
            let (mut z, mut v, mut upd) = (std::vec![0u8; big_n], std::vec![0.0; big_n], std::vec![0u8; big_n]);
            let (mut inn, mut s) = (std::vec![0.0; big_n * p], std::vec![0.0; big_n * p * p]);
            let out = EstimateOut { x: &mut xs, p: &mut ps, zone: &mut z, v: &mut v, updated: &mut upd,
                                    innovation: &mut inn, innovation_cov: &mut s };
            if estimate_into(&m, method, &u, &y, &x0, &p0, out).is_ok() {
                prop_assert!(finite(&xs) && finite(&ps));
            }
        }
        Ok(())
}

#[allow(clippy::too_many_arguments)]
fn particles_and_tracker(rc: Recipe, x0: Vec<f64>, p0: Vec<f64>, u: Vec<f64>, y: Vec<f64>, theta: [f64; 3],
                         q_theta: [f64; 3]) -> Result<(), TestCaseError> {
        let Some(m) = rc.model() else { return Ok(()) };
        let (n, p) = (m.n(), m.p());
        let mut l0 = std::vec![0.0; n * n];
        for i in 0..n {
            l0[i * n + i] = p0[i * n + i];
        }
        for method in [ParticleMethod::Pf, ParticleMethod::Rbpf] {
            let cfg = ParticleConfig { method, particles: 8, seed: 1, ess_threshold: 0.5, x0: &x0, l0: &l0,
                                       lq: m.q_factor() };
            let Ok(mut f) = ParticleFilter::new(&m, &cfg) else { continue };
            for k in 0..u.len() {
                match f.step(&m, u[k], &y[k * p..(k + 1) * p]) {
                    Ok(_) => prop_assert!(finite(f.x()) && finite(f.cov()), "{method:?} step {k}"),
                    Err(_) => break,
                }
            }
        }
        let mut cov = [0.0; 9];
        for i in 0..3 {
            cov[i * 3 + i] = theta[i].abs();
        }
        let cfg = TrackConfig { x0: &x0, p0: &p0, theta0: theta, theta_cov0: cov, q_theta, track_m2: true };
        if let Ok(mut t) = Tracker::new(&m, &cfg) {
            let mut c = std::vec![0.0; n * n];
            for k in 0..u.len() {
                match t.step(&m, u[k], &y[k * p..(k + 1) * p]) {
                    Ok(_) => {
                        t.cov_into(&mut c);
                        prop_assert!(finite(t.x()) && finite(&c) && finite(&t.theta()) && finite(&t.theta_cov()),
                                     "track step {k}");
                    }
                    Err(_) => break,
                }
            }
        }
    Ok(())
}
