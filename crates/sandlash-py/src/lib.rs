//! The Python binding of `sandlash-core`: numpy arrays in and out, core errors mapped to
//! Python exceptions, and results as frozen objects with named fields. No mathematics
//! lives here; the long loops run with the GIL released. `python/sandlash/_core.pyi`
//! is the typed description of everything this module defines (tests/test_stub.py
//! keeps the two in step).

use numpy::ndarray::{Array1, Array2, Array3};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArray3, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::create_exception;
use pyo3::exceptions::{PyArithmeticError, PyValueError};
use pyo3::prelude::*;
use sandlash_core::{self as core, Backlash, Error, Estimator, FilterState, Method, Model, ModelSpec, Zone};

create_exception!(sandlash._core, DimensionError, PyValueError, "An array has the wrong shape or exceeds the core's capacity.");
create_exception!(sandlash._core, NonFiniteError, PyValueError, "A value that must be finite is NaN or infinite.");
create_exception!(sandlash._core, InvalidParameterError, PyValueError, "A parameter violates its constraint.");
create_exception!(sandlash._core, NumericalError, PyArithmeticError, "A matrix lost positive definiteness during a run.");
create_exception!(sandlash._core, DivergenceError, NumericalError, "A run diverged: a value it computes became non-finite at a step.");

/// Maps each core error to its own Python exception.
fn to_py(e: Error) -> PyErr {
    let msg = e.to_string();
    match e {
        Error::Dimension { .. } | Error::TooLarge { .. } => DimensionError::new_err(msg),
        Error::NonFinite { .. } => NonFiniteError::new_err(msg),
        Error::Invalid { .. } => InvalidParameterError::new_err(msg),
        Error::NotPositiveDefinite { .. } => NumericalError::new_err(msg),
        Error::Diverged { .. } => DivergenceError::new_err(msg),
    }
}

fn slice<'a, T: numpy::Element, D: numpy::ndarray::Dimension>(
    a: &'a numpy::PyReadonlyArray<'_, T, D>,
    field: &str,
) -> PyResult<&'a [T]> {
    a.as_slice().map_err(|_| DimensionError::new_err(format!("{field} must be a C-contiguous array")))
}

fn method_from(name: &str) -> PyResult<Method> {
    Method::from_name(name).ok_or_else(|| PyValueError::new_err(format!("method must be one of 'mkf', 'skf', 'kf', 'ukf', got {name:?}")))
}

type F1 = Py<PyArray1<f64>>;
type F2 = Py<PyArray2<f64>>;
type F3 = Py<PyArray3<f64>>;
type U1 = Py<PyArray1<u8>>;
type B1 = Py<PyArray1<bool>>;

fn mat<'py>(py: Python<'py>, data: &[f64], rows: usize, cols: usize) -> Bound<'py, PyArray2<f64>> {
    Array2::from_shape_vec((rows, cols), data.to_vec()).expect("shape").into_pyarray(py)
}

fn vec1<'py>(py: Python<'py>, data: &[f64]) -> Bound<'py, PyArray1<f64>> {
    PyArray1::from_slice(py, data)
}

fn own2(py: Python<'_>, data: Vec<f64>, rows: usize, cols: usize) -> F2 {
    Array2::from_shape_vec((rows, cols), data).expect("shape").into_pyarray(py).unbind()
}

fn own3(py: Python<'_>, data: Vec<f64>, a: usize, b: usize, c: usize) -> F3 {
    Array3::from_shape_vec((a, b, c), data).expect("shape").into_pyarray(py).unbind()
}

/// A checked sandwich system with its switched model (core `Model`).
#[pyclass(frozen, module = "sandlash._core")]
struct CoreModel {
    inner: Model,
}

/// The switched pseudo-linear model of a [`CoreModel`] (eqs. (8)-(11)): A_i of the
/// three zones, the KF's cascade A_kf, B, C and the eta_i (eta2 multiplies v(k-1)).
#[pyclass(frozen, get_all, module = "sandlash._core")]
#[allow(non_snake_case)]
struct SwitchedMatrices {
    A1: F2,
    A2: F2,
    A3: F2,
    A_kf: F2,
    B: F1,
    C: F2,
    eta1: F1,
    eta2: F1,
    eta3: F1,
}

#[pymethods]
impl CoreModel {
    #[new]
    #[allow(clippy::too_many_arguments)]
    fn new(
        a11: PyReadonlyArray2<'_, f64>,
        b11: PyReadonlyArray1<'_, f64>,
        c1: PyReadonlyArray1<'_, f64>,
        backlash: (f64, f64, f64, f64, f64),
        a22: PyReadonlyArray2<'_, f64>,
        b22: PyReadonlyArray1<'_, f64>,
        c2: PyReadonlyArray2<'_, f64>,
        q: PyReadonlyArray2<'_, f64>,
        r: PyReadonlyArray2<'_, f64>,
    ) -> PyResult<Self> {
        let (m1, m2, d1, d2, v0) = backlash;
        let spec = ModelSpec {
            n1: a11.shape()[0],
            n2: a22.shape()[0],
            p: c2.shape()[0],
            a11: slice(&a11, "A11")?,
            b11: slice(&b11, "B11")?,
            c1: slice(&c1, "C1")?,
            backlash: Backlash { m1, m2, d1, d2, v0 },
            a22: slice(&a22, "A22")?,
            b22: slice(&b22, "B22")?,
            c2: slice(&c2, "C2")?,
            q: slice(&q, "Q")?,
            r: slice(&r, "R")?,
        };
        Ok(CoreModel { inner: Model::new(&spec).map_err(to_py)? })
    }

    /// The A_i, A_kf, B, C and eta_i of the switched model.
    fn switched(&self, py: Python<'_>) -> SwitchedMatrices {
        let m = &self.inner;
        let (n, p) = (m.n(), m.p());
        SwitchedMatrices {
            A1: mat(py, m.a(Zone::Rising), n, n).unbind(),
            A2: mat(py, m.a(Zone::Memory), n, n).unbind(),
            A3: mat(py, m.a(Zone::Falling), n, n).unbind(),
            A_kf: mat(py, m.a_kf(), n, n).unbind(),
            B: vec1(py, m.b()).unbind(),
            C: mat(py, m.c(), p, n).unbind(),
            eta1: vec1(py, m.eta1()).unbind(),
            eta2: vec1(py, m.eta2()).unbind(),
            eta3: vec1(py, m.eta3()).unbind(),
        }
    }
}

/// What [`backlash_apply`] returns: v(k) and the zone code (1, 2, 3) of each sample.
#[pyclass(frozen, get_all, module = "sandlash._core")]
struct BacklashResult {
    v: F1,
    zone: U1,
}

/// The backlash on a whole sequence.
#[pyfunction]
fn backlash_apply(py: Python<'_>, params: (f64, f64, f64, f64, f64), o: PyReadonlyArray1<'_, f64>) -> PyResult<BacklashResult> {
    let (m1, m2, d1, d2, v0) = params;
    let b = Backlash::new(m1, m2, d1, d2, v0).map_err(to_py)?;
    let o = slice(&o, "o")?;
    let n = o.len();
    let (v, zone) = py
        .detach(|| {
            let mut v = vec![0.0; n];
            let mut zone = vec![0u8; n];
            b.apply_into(o, &mut v, &mut zone).map(|_| (v, zone))
        })
        .map_err(to_py)?;
    Ok(BacklashResult { v: v.into_pyarray(py).unbind(), zone: zone.into_pyarray(py).unbind() })
}

/// What [`simulate`] and [`simulate_wear`] return, N rows each: the noisy system's x, y,
/// o, v, zone and the clean twin's x_clean, y_clean.
#[pyclass(frozen, get_all, module = "sandlash._core")]
struct SimulateResult {
    x: F2,
    y: F2,
    x_clean: F2,
    y_clean: F2,
    o: F1,
    v: F1,
    zone: U1,
}

/// The buffers of a simulation, owned: lent to the core, then moved into numpy arrays.
struct SimBuffers {
    n: usize,
    p: usize,
    big_n: usize,
    x: Vec<f64>,
    y: Vec<f64>,
    xc: Vec<f64>,
    yc: Vec<f64>,
    o: Vec<f64>,
    v: Vec<f64>,
    zone: Vec<u8>,
}

impl SimBuffers {
    fn new(n: usize, p: usize, big_n: usize) -> Self {
        SimBuffers {
            n,
            p,
            big_n,
            x: vec![0.0; big_n * n],
            y: vec![0.0; big_n * p],
            xc: vec![0.0; big_n * n],
            yc: vec![0.0; big_n * p],
            o: vec![0.0; big_n],
            v: vec![0.0; big_n],
            zone: vec![0u8; big_n],
        }
    }

    fn out(&mut self) -> core::SimulateOut<'_> {
        core::SimulateOut { x: &mut self.x, y: &mut self.y, x_clean: &mut self.xc, y_clean: &mut self.yc, o: &mut self.o, v: &mut self.v, zone: &mut self.zone }
    }

    fn into_py(self, py: Python<'_>) -> SimulateResult {
        let (n, p, big_n) = (self.n, self.p, self.big_n);
        SimulateResult {
            x: own2(py, self.x, big_n, n),
            y: own2(py, self.y, big_n, p),
            x_clean: own2(py, self.xc, big_n, n),
            y_clean: own2(py, self.yc, big_n, p),
            o: self.o.into_pyarray(py).unbind(),
            v: self.v.into_pyarray(py).unbind(),
            zone: self.zone.into_pyarray(py).unbind(),
        }
    }
}

/// Simulation with given noise (w: N x n, r: N x p).
#[pyfunction]
fn simulate(
    py: Python<'_>,
    model: &CoreModel,
    u: PyReadonlyArray1<'_, f64>,
    x0: PyReadonlyArray1<'_, f64>,
    w: PyReadonlyArray2<'_, f64>,
    r: PyReadonlyArray2<'_, f64>,
) -> PyResult<SimulateResult> {
    let m = &model.inner;
    let (u, x0, w, r) = (slice(&u, "u")?, slice(&x0, "x0")?, slice(&w, "w")?, slice(&r, "r")?);
    let buf = py
        .detach(|| {
            let mut buf = SimBuffers::new(m.n(), m.p(), u.len());
            core::simulate_into(m, u, x0, w, r, buf.out()).map(|_| buf)
        })
        .map_err(to_py)?;
    Ok(buf.into_py(py))
}

/// Simulation with given noise and the backlash half-widths d1[k], d2[k] of each step
/// (the model's m1, m2, v0).
#[pyfunction]
#[allow(clippy::too_many_arguments)]
fn simulate_wear(
    py: Python<'_>,
    model: &CoreModel,
    u: PyReadonlyArray1<'_, f64>,
    x0: PyReadonlyArray1<'_, f64>,
    w: PyReadonlyArray2<'_, f64>,
    r: PyReadonlyArray2<'_, f64>,
    d1: PyReadonlyArray1<'_, f64>,
    d2: PyReadonlyArray1<'_, f64>,
) -> PyResult<SimulateResult> {
    let m = &model.inner;
    let (u, x0, w, r) = (slice(&u, "u")?, slice(&x0, "x0")?, slice(&w, "w")?, slice(&r, "r")?);
    let wear = core::Wear { d1: slice(&d1, "d1")?, d2: slice(&d2, "d2")? };
    let buf = py
        .detach(|| {
            let mut buf = SimBuffers::new(m.n(), m.p(), u.len());
            core::simulate_wear_into(m, u, x0, w, r, wear, buf.out()).map(|_| buf)
        })
        .map_err(to_py)?;
    Ok(buf.into_py(py))
}

/// The clean system's output only (w = r = 0) from x0: (N, p).
#[pyfunction]
fn clean_output<'py>(py: Python<'py>, model: &CoreModel, u: PyReadonlyArray1<'py, f64>, x0: PyReadonlyArray1<'py, f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let m = &model.inner;
    let (u, x0) = (slice(&u, "u")?, slice(&x0, "x0")?);
    let (p, big_n) = (m.p(), u.len());
    let y = py
        .detach(|| {
            let mut y = vec![0.0; big_n * p];
            core::clean_output_into(m, u, x0, &mut y).map(|_| y)
        })
        .map_err(to_py)?;
    Ok(Array2::from_shape_vec((big_n, p), y).expect("shape").into_pyarray(py))
}

/// What [`estimate`] and [`particle_estimate`] return, N rows each: the estimate x̂(k),
/// its covariance P(k), zone(k), v̂(k), whether y(k) was used, the innovation and its
/// covariance (NaN where not used), and the particle filters' ESS (None for the
/// Kalman methods).
#[pyclass(frozen, get_all, module = "sandlash._core")]
struct EstimateResult {
    x: F2,
    #[pyo3(name = "P")]
    cov: F3,
    zone: U1,
    v: F1,
    updated: B1,
    innovation: F2,
    innovation_cov: F3,
    ess: Option<F1>,
}

/// What [`track`] returns: the fields of [`EstimateResult`] (without `ess`) and the
/// mean `theta` (N x 3) of (d1, d2, m2) with its covariance `theta_cov` (N x 3 x 3).
#[pyclass(frozen, get_all, module = "sandlash._core")]
struct TrackResult {
    x: F2,
    #[pyo3(name = "P")]
    cov: F3,
    zone: U1,
    v: F1,
    updated: B1,
    innovation: F2,
    innovation_cov: F3,
    theta: F2,
    theta_cov: F3,
}

/// The per-step outputs of a batch run (kalman, unscented, particle, tracker), owned:
/// allocated once, lent to the core as an `EstimateOut`, then moved into numpy arrays.
struct Records {
    n: usize,
    p: usize,
    big_n: usize,
    x: Vec<f64>,
    cov: Vec<f64>,
    zone: Vec<u8>,
    v: Vec<f64>,
    updated: Vec<u8>,
    innov: Vec<f64>,
    s: Vec<f64>,
}

impl Records {
    fn new(n: usize, p: usize, big_n: usize) -> Self {
        Records {
            n,
            p,
            big_n,
            x: vec![0.0; big_n * n],
            cov: vec![0.0; big_n * n * n],
            zone: vec![0u8; big_n],
            v: vec![0.0; big_n],
            updated: vec![0u8; big_n],
            innov: vec![0.0; big_n * p],
            s: vec![0.0; big_n * p * p],
        }
    }

    fn out(&mut self) -> core::EstimateOut<'_> {
        core::EstimateOut {
            x: &mut self.x,
            p: &mut self.cov,
            zone: &mut self.zone,
            v: &mut self.v,
            updated: &mut self.updated,
            innovation: &mut self.innov,
            innovation_cov: &mut self.s,
        }
    }

    fn into_py(self, py: Python<'_>, ess: Option<Vec<f64>>) -> EstimateResult {
        let (n, p, big_n) = (self.n, self.p, self.big_n);
        let updated: Vec<bool> = self.updated.into_iter().map(|b| b != 0).collect();
        EstimateResult {
            x: own2(py, self.x, big_n, n),
            cov: own3(py, self.cov, big_n, n, n),
            zone: self.zone.into_pyarray(py).unbind(),
            v: self.v.into_pyarray(py).unbind(),
            updated: Array1::from_vec(updated).into_pyarray(py).unbind(),
            innovation: own2(py, self.innov, big_n, p),
            innovation_cov: own3(py, self.s, big_n, p, p),
            ess: ess.map(|e| e.into_pyarray(py).unbind()),
        }
    }
}

/// A filter over a whole record.
#[pyfunction]
#[allow(clippy::too_many_arguments)]
fn estimate(
    py: Python<'_>,
    model: &CoreModel,
    method: &str,
    u: PyReadonlyArray1<'_, f64>,
    y: PyReadonlyArray2<'_, f64>,
    x0: PyReadonlyArray1<'_, f64>,
    p0: PyReadonlyArray2<'_, f64>,
) -> PyResult<EstimateResult> {
    let m = &model.inner;
    let method = method_from(method)?;
    let (u, y, x0, p0) = (slice(&u, "u")?, slice(&y, "y")?, slice(&x0, "x0")?, slice(&p0, "P0")?);
    let rec = py
        .detach(|| {
            let mut rec = Records::new(m.n(), m.p(), u.len());
            core::estimate_into(m, method, u, y, x0, p0, rec.out()).map(|_| rec)
        })
        .map_err(to_py)?;
    Ok(rec.into_py(py, None))
}

/// The `#[pymethods]` of a streaming filter class (a struct with `model: Model` and a
/// `filter` implementing the core's `FilterState`): the class's own methods as given,
/// plus the getters every running filter has, written once for both classes.
macro_rules! streaming_filter_methods {
    ($ty:ident, $($own:tt)*) => {
        #[pymethods]
        impl $ty {
            $($own)*

            #[getter]
            fn k(&self) -> usize {
                self.filter.k()
            }
            #[getter]
            fn x<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
                vec1(py, self.filter.x())
            }
            #[getter]
            #[allow(non_snake_case)]
            fn P<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
                let n = self.model.n();
                let mut cov = vec![0.0; n * n];
                self.filter.cov_into(&mut cov);
                mat(py, &cov, n, n)
            }
            #[getter]
            fn zone(&self) -> u8 {
                self.filter.zone()
            }
            #[getter]
            fn v(&self) -> f64 {
                self.filter.v()
            }
            #[getter]
            fn o(&self) -> f64 {
                self.filter.o()
            }
            #[getter]
            fn updated(&self) -> bool {
                self.filter.updated()
            }
            #[getter]
            fn innovation<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
                vec1(py, self.filter.innovation())
            }
            #[getter]
            fn innovation_cov<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
                let p = self.model.p();
                mat(py, self.filter.innovation_cov(), p, p)
            }
        }
    };
}

/// A running filter for one-sample-at-a-time use: the model and the filter state.
#[pyclass(module = "sandlash._core")]
struct CoreFilter {
    model: Model,
    filter: Estimator,
}

streaming_filter_methods! {
CoreFilter,
    #[new]
    fn new(model: &CoreModel, method: &str, x0: PyReadonlyArray1<'_, f64>, p0: PyReadonlyArray2<'_, f64>) -> PyResult<Self> {
        let method = method_from(method)?;
        let filter = Estimator::new(&model.inner, method, slice(&x0, "x0")?, slice(&p0, "P0")?).map_err(to_py)?;
        Ok(CoreFilter { model: model.inner.clone(), filter })
    }

    /// One step with u(k) and y(k+1); returns whether the update was applied.
    fn step(&mut self, u: f64, y: PyReadonlyArray1<'_, f64>) -> PyResult<bool> {
        self.filter.step(&self.model, u, slice(&y, "y")?).map_err(to_py)
    }

}

// ---- online backlash tracking ----

/// The unscented backlash tracker over a whole record. `theta0` is the prior mean of
/// (d1, d2, m2), `theta_cov0` its covariance (3 x 3), `q_theta` the random-walk
/// variances per step; a parameter with zero prior variance and zero drift is held
/// fixed, and m2 is held fixed unless `track_m2`.
#[pyfunction]
#[allow(clippy::too_many_arguments)]
fn track(
    py: Python<'_>,
    model: &CoreModel,
    u: PyReadonlyArray1<'_, f64>,
    y: PyReadonlyArray2<'_, f64>,
    x0: PyReadonlyArray1<'_, f64>,
    p0: PyReadonlyArray2<'_, f64>,
    theta0: [f64; 3],
    theta_cov0: PyReadonlyArray2<'_, f64>,
    q_theta: [f64; 3],
    track_m2: bool,
) -> PyResult<TrackResult> {
    let m = &model.inner;
    let (u, y, x0, p0) = (slice(&u, "u")?, slice(&y, "y")?, slice(&x0, "x0")?, slice(&p0, "P0")?);
    let tc = slice(&theta_cov0, "theta_cov0")?;
    if tc.len() != 9 {
        return Err(DimensionError::new_err(format!("theta_cov0 has {} entries, expected 9 (3 x 3)", tc.len())));
    }
    let mut theta_cov = [0.0; 9];
    theta_cov.copy_from_slice(tc);
    let cfg = core::TrackConfig { x0, p0, theta0, theta_cov0: theta_cov, q_theta, track_m2 };
    let big_n = u.len();
    let (rec, th, thc) = py
        .detach(|| {
            let mut rec = Records::new(m.n(), m.p(), big_n);
            let mut th = vec![0.0; big_n * 3];
            let mut thc = vec![0.0; big_n * 9];
            let out = core::TrackOut { est: rec.out(), theta: &mut th, theta_cov: &mut thc };
            core::track_into(m, &cfg, u, y, out).map(|_| (rec, th, thc))
        })
        .map_err(to_py)?;
    let e = rec.into_py(py, None);
    Ok(TrackResult {
        x: e.x,
        cov: e.cov,
        zone: e.zone,
        v: e.v,
        updated: e.updated,
        innovation: e.innovation,
        innovation_cov: e.innovation_cov,
        theta: own2(py, th, big_n, 3),
        theta_cov: own3(py, thc, big_n, 3, 3),
    })
}

// ---- particle filters (pf, rbpf) ----

fn particle_method_from(name: &str) -> PyResult<core::ParticleMethod> {
    core::ParticleMethod::from_name(name).ok_or_else(|| PyValueError::new_err(format!("method must be one of 'pf', 'rbpf', got {name:?}")))
}

/// A particle filter over a whole record (the result's `ess` is set). `x0` is the prior
/// mean, `l0` a lower-triangular factor of the prior covariance the cloud is drawn
/// from, `lq` a lower-triangular factor of Q.
#[pyfunction]
#[allow(clippy::too_many_arguments)]
fn particle_estimate(
    py: Python<'_>,
    model: &CoreModel,
    method: &str,
    u: PyReadonlyArray1<'_, f64>,
    y: PyReadonlyArray2<'_, f64>,
    x0: PyReadonlyArray1<'_, f64>,
    l0: PyReadonlyArray2<'_, f64>,
    lq: PyReadonlyArray2<'_, f64>,
    particles: usize,
    seed: u64,
    ess_threshold: f64,
) -> PyResult<EstimateResult> {
    let m = &model.inner;
    let method = particle_method_from(method)?;
    let (u, y, x0, l0, lq) = (slice(&u, "u")?, slice(&y, "y")?, slice(&x0, "x0")?, slice(&l0, "L0")?, slice(&lq, "LQ")?);
    let cfg = core::ParticleConfig { method, particles, seed, ess_threshold, x0, l0, lq };
    let (rec, ess) = py
        .detach(|| {
            let mut rec = Records::new(m.n(), m.p(), u.len());
            let mut ess = vec![0.0; u.len()];
            core::particle_estimate_into(m, &cfg, u, y, rec.out(), &mut ess).map(|_| (rec, ess))
        })
        .map_err(to_py)?;
    Ok(rec.into_py(py, Some(ess)))
}

/// A running particle filter for one-sample-at-a-time use: the model and the cloud.
/// Its getters have the names of `CoreFilter`'s, plus `ess` and the cloud's.
#[pyclass(module = "sandlash._core")]
struct CoreParticleFilter {
    model: Model,
    filter: core::ParticleFilter,
}

streaming_filter_methods! {
CoreParticleFilter,
    #[new]
    #[allow(clippy::too_many_arguments)]
    fn new(
        model: &CoreModel,
        method: &str,
        x0: PyReadonlyArray1<'_, f64>,
        l0: PyReadonlyArray2<'_, f64>,
        lq: PyReadonlyArray2<'_, f64>,
        particles: usize,
        seed: u64,
        ess_threshold: f64,
    ) -> PyResult<Self> {
        let method = particle_method_from(method)?;
        let cfg = core::ParticleConfig {
            method,
            particles,
            seed,
            ess_threshold,
            x0: slice(&x0, "x0")?,
            l0: slice(&l0, "L0")?,
            lq: slice(&lq, "LQ")?,
        };
        let filter = core::ParticleFilter::new(&model.inner, &cfg).map_err(to_py)?;
        Ok(CoreParticleFilter { model: model.inner.clone(), filter })
    }

    /// One step with u(k) and y(k+1); returns whether y(k+1) was used. Runs with the
    /// GIL released (a step over many particles takes a while).
    fn step(&mut self, py: Python<'_>, u: f64, y: PyReadonlyArray1<'_, f64>) -> PyResult<bool> {
        let y = slice(&y, "y")?;
        let (model, filter) = (&self.model, &mut self.filter);
        py.detach(|| filter.step(model, u, y)).map_err(to_py)
    }

    #[getter]
    fn particles(&self) -> usize {
        self.filter.particles()
    }
    #[getter]
    fn ess(&self) -> f64 {
        self.filter.ess()
    }
    #[getter]
    fn resampled(&self) -> bool {
        self.filter.resampled()
    }
    /// The particles' states, (particles, n): [x1; x2] for pf, [x1; m2] for rbpf.
    #[getter]
    fn particle_states<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        mat(py, self.filter.particle_states(), self.filter.particles(), self.model.n())
    }
    /// The particles' normalised weights, (particles,).
    #[getter]
    fn weights<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vec1(py, self.filter.weights())
    }
    /// Indices of the particles the current ones were copied from at the last
    /// resampling (valid when `resampled`).
    #[getter]
    fn ancestors<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<u32>> {
        PyArray1::from_slice(py, self.filter.ancestors())
    }
    /// For rbpf the shared covariance P2 of x2 given a particle (n2 x n2, flattened);
    /// empty for pf.
    #[getter]
    fn conditional_cov<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vec1(py, self.filter.conditional_cov())
    }
}

// ---- identification ----

/// What [`recursive_pls`] returns: the final regression parameters `p`, their history
/// (passes * N rows, the parameters after the update at each sample of each pass, NaN
/// where none was made), which rows were updated, and the RMS of the a-priori
/// residuals of each pass.
#[pyclass(frozen, get_all, module = "sandlash._core")]
struct RecursivePlsResult {
    p: F1,
    history: F2,
    updated: B1,
    residual_rms: F1,
}

/// Recursive pseudo-linear least squares (core `RecursivePls`) over `passes` passes of
/// the record, from the regression parameters `p` with covariance `p0` I. `progress`
/// (optional) is called with (done, passes) after each pass; the passes themselves run
/// with the GIL released.
#[pyfunction]
#[pyo3(signature = (n1, n2, u, y, p, passes, p0, forgetting, m2_guard, progress=None))]
#[allow(clippy::too_many_arguments)]
fn recursive_pls(
    py: Python<'_>,
    n1: usize,
    n2: usize,
    u: PyReadonlyArray1<'_, f64>,
    y: PyReadonlyArray1<'_, f64>,
    p: PyReadonlyArray1<'_, f64>,
    passes: usize,
    p0: f64,
    forgetting: f64,
    m2_guard: f64,
    progress: Option<Bound<'_, PyAny>>,
) -> PyResult<RecursivePlsResult> {
    let (u, y, p) = (slice(&u, "u")?, slice(&y, "y")?, slice(&p, "p")?);
    if passes == 0 {
        return Err(InvalidParameterError::new_err("passes must be at least 1"));
    }
    let cfg = core::RecursiveConfig { n1, n2, forgetting, m2_guard };
    let mut rls = core::RecursivePls::new(cfg, p, p0).map_err(to_py)?;
    let (big_n, size) = (u.len(), p.len());
    let mut history = vec![f64::NAN; passes * big_n * size];
    let mut updated = vec![false; passes * big_n];
    let mut rms = vec![0.0; passes];
    for ps in 0..passes {
        let rows = &mut history[ps * big_n * size..(ps + 1) * big_n * size];
        let upd = &mut updated[ps * big_n..(ps + 1) * big_n];
        rms[ps] = py.detach(|| rls.pass(u, y, rows, upd)).map_err(to_py)?;
        if let Some(f) = &progress {
            f.call1((ps + 1, passes))?;
        }
    }
    Ok(RecursivePlsResult {
        p: vec1(py, rls.params()).unbind(),
        history: own2(py, history, passes * big_n, size),
        updated: updated.into_pyarray(py).unbind(),
        residual_rms: rms.into_pyarray(py).unbind(),
    })
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add_class::<CoreModel>()?;
    m.add_class::<SwitchedMatrices>()?;
    m.add_class::<CoreFilter>()?;
    m.add_class::<CoreParticleFilter>()?;
    m.add_class::<BacklashResult>()?;
    m.add_class::<SimulateResult>()?;
    m.add_class::<EstimateResult>()?;
    m.add_class::<TrackResult>()?;
    m.add_class::<RecursivePlsResult>()?;
    m.add_function(wrap_pyfunction!(backlash_apply, m)?)?;
    m.add_function(wrap_pyfunction!(simulate, m)?)?;
    m.add_function(wrap_pyfunction!(simulate_wear, m)?)?;
    m.add_function(wrap_pyfunction!(clean_output, m)?)?;
    m.add_function(wrap_pyfunction!(estimate, m)?)?;
    m.add_function(wrap_pyfunction!(particle_estimate, m)?)?;
    m.add_function(wrap_pyfunction!(track, m)?)?;
    m.add_function(wrap_pyfunction!(recursive_pls, m)?)?;
    m.add("DimensionError", py.get_type::<DimensionError>())?;
    m.add("NonFiniteError", py.get_type::<NonFiniteError>())?;
    m.add("InvalidParameterError", py.get_type::<InvalidParameterError>())?;
    m.add("NumericalError", py.get_type::<NumericalError>())?;
    m.add("DivergenceError", py.get_type::<DivergenceError>())?;
    m.add("MAX_STATES", core::MAX_STATES)?;
    m.add("MAX_OUTPUTS", core::MAX_OUTPUTS)?;
    m.add("MAX_PARTICLES", core::MAX_PARTICLES)?;
    m.add("M2_FLOOR", core::M2_FLOOR)?;
    Ok(())
}
