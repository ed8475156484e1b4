//! The Python binding of `sandlash-core`: numpy arrays in and out, core errors mapped to
//! Python exceptions. No mathematics lives here; the long loops run with the GIL
//! released.

use numpy::ndarray::{Array1, Array2, Array3};
use numpy::{IntoPyArray, PyUntypedArrayMethods, PyArray1, PyArray2, PyArray3, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::create_exception;
use pyo3::exceptions::{PyArithmeticError, PyValueError};
use pyo3::prelude::*;
use sandlash_core::{self as core, Backlash, Error, Estimator, Method, Model, ModelSpec, Zone};

create_exception!(_core, DimensionError, PyValueError, "An array has the wrong shape or exceeds the core's capacity.");
create_exception!(_core, NonFiniteError, PyValueError, "A value that must be finite is NaN or infinite.");
create_exception!(_core, InvalidParameterError, PyValueError, "A parameter violates its constraint.");
create_exception!(_core, NumericalError, PyArithmeticError, "A matrix lost positive definiteness during a run.");

/// Maps each core error to its own Python exception.
fn to_py(e: Error) -> PyErr {
    let msg = e.to_string();
    match e {
        Error::Dimension { .. } | Error::TooLarge { .. } => DimensionError::new_err(msg),
        Error::NonFinite { .. } => NonFiniteError::new_err(msg),
        Error::Invalid { .. } => InvalidParameterError::new_err(msg),
        Error::NotPositiveDefinite { .. } => NumericalError::new_err(msg),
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

fn mat<'py>(py: Python<'py>, data: &[f64], rows: usize, cols: usize) -> Bound<'py, PyArray2<f64>> {
    Array2::from_shape_vec((rows, cols), data.to_vec()).expect("shape").into_pyarray(py)
}

fn vec1<'py>(py: Python<'py>, data: &[f64]) -> Bound<'py, PyArray1<f64>> {
    PyArray1::from_slice(py, data)
}

/// A checked sandwich system with its switched model (core `Model`).
#[pyclass(frozen, module = "sandlash._core")]
struct CoreModel {
    inner: Model,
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

    /// (A1, A2, A3, A_kf, B, C, eta1, eta2, eta3) of the switched model.
    #[allow(clippy::type_complexity)]
    fn switched<'py>(
        &self,
        py: Python<'py>,
    ) -> (
        Bound<'py, PyArray2<f64>>,
        Bound<'py, PyArray2<f64>>,
        Bound<'py, PyArray2<f64>>,
        Bound<'py, PyArray2<f64>>,
        Bound<'py, PyArray1<f64>>,
        Bound<'py, PyArray2<f64>>,
        Bound<'py, PyArray1<f64>>,
        Bound<'py, PyArray1<f64>>,
        Bound<'py, PyArray1<f64>>,
    ) {
        let m = &self.inner;
        let (n, p) = (m.n(), m.p());
        (
            mat(py, m.a(Zone::Rising), n, n),
            mat(py, m.a(Zone::Memory), n, n),
            mat(py, m.a(Zone::Falling), n, n),
            mat(py, m.a_kf(), n, n),
            vec1(py, m.b()),
            mat(py, m.c(), p, n),
            vec1(py, m.eta1()),
            vec1(py, m.eta2()),
            vec1(py, m.eta3()),
        )
    }
}

/// The backlash on a whole sequence: returns (v, zone).
#[pyfunction]
fn backlash_apply<'py>(
    py: Python<'py>,
    params: (f64, f64, f64, f64, f64),
    o: PyReadonlyArray1<'py, f64>,
) -> PyResult<(Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<u8>>)> {
    let (m1, m2, d1, d2, v0) = params;
    let b = Backlash::new(m1, m2, d1, d2, v0).map_err(to_py)?;
    let o = slice(&o, "o")?;
    let n = o.len();
    let (v, zone) = py.detach(|| {
        let mut v = vec![0.0; n];
        let mut zone = vec![0u8; n];
        b.apply_into(o, &mut v, &mut zone).map(|_| (v, zone))
    })
    .map_err(to_py)?;
    Ok((v.into_pyarray(py), zone.into_pyarray(py)))
}

type F2<'py> = Bound<'py, PyArray2<f64>>;
type F1<'py> = Bound<'py, PyArray1<f64>>;
type F3<'py> = Bound<'py, PyArray3<f64>>;
/// The arrays of a batch run: (x, P, zone, v, updated, innovation, S).
type EstimateArrays<'py> = (F2<'py>, F3<'py>, Bound<'py, PyArray1<u8>>, F1<'py>, Bound<'py, PyArray1<bool>>, F2<'py>, F3<'py>);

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

    fn into_py(self, py: Python<'_>) -> EstimateArrays<'_> {
        let (n, p, big_n) = (self.n, self.p, self.big_n);
        let updated: Vec<bool> = self.updated.into_iter().map(|b| b != 0).collect();
        (
            Array2::from_shape_vec((big_n, n), self.x).expect("shape").into_pyarray(py),
            Array3::from_shape_vec((big_n, n, n), self.cov).expect("shape").into_pyarray(py),
            self.zone.into_pyarray(py),
            self.v.into_pyarray(py),
            Array1::from_vec(updated).into_pyarray(py),
            Array2::from_shape_vec((big_n, p), self.innov).expect("shape").into_pyarray(py),
            Array3::from_shape_vec((big_n, p, p), self.s).expect("shape").into_pyarray(py),
        )
    }
}

/// Simulation with given noise: returns (x, y, x_clean, y_clean, o, v, zone).
#[pyfunction]
#[allow(clippy::type_complexity)]
fn simulate<'py>(
    py: Python<'py>,
    model: &CoreModel,
    u: PyReadonlyArray1<'py, f64>,
    x0: PyReadonlyArray1<'py, f64>,
    w: PyReadonlyArray2<'py, f64>,
    r: PyReadonlyArray2<'py, f64>,
) -> PyResult<(F2<'py>, F2<'py>, F2<'py>, F2<'py>, F1<'py>, F1<'py>, Bound<'py, PyArray1<u8>>)> {
    let m = &model.inner;
    let (u, x0, w, r) = (slice(&u, "u")?, slice(&x0, "x0")?, slice(&w, "w")?, slice(&r, "r")?);
    let (n, p, big_n) = (m.n(), m.p(), u.len());
    let res = py.detach(|| {
        let mut x = vec![0.0; big_n * n];
        let mut y = vec![0.0; big_n * p];
        let mut xc = vec![0.0; big_n * n];
        let mut yc = vec![0.0; big_n * p];
        let mut o = vec![0.0; big_n];
        let mut v = vec![0.0; big_n];
        let mut zone = vec![0u8; big_n];
        let out = core::SimulateOut { x: &mut x, y: &mut y, x_clean: &mut xc, y_clean: &mut yc, o: &mut o, v: &mut v, zone: &mut zone };
        core::simulate_into(m, u, x0, w, r, out).map(|_| (x, y, xc, yc, o, v, zone))
    });
    let (x, y, xc, yc, o, v, zone) = res.map_err(to_py)?;
    let a2 = |d: Vec<f64>, c: usize| Array2::from_shape_vec((big_n, c), d).expect("shape").into_pyarray(py);
    Ok((a2(x, n), a2(y, p), a2(xc, n), a2(yc, p), o.into_pyarray(py), v.into_pyarray(py), zone.into_pyarray(py)))
}

/// The clean system's output only (w = r = 0) from x0: (N, p).
#[pyfunction]
fn clean_output<'py>(py: Python<'py>, model: &CoreModel, u: PyReadonlyArray1<'py, f64>, x0: PyReadonlyArray1<'py, f64>) -> PyResult<F2<'py>> {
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

/// A filter over a whole record: returns (x, P, zone, v, updated, innovation, S).
#[pyfunction]
#[allow(clippy::type_complexity, clippy::too_many_arguments)]
fn estimate<'py>(
    py: Python<'py>,
    model: &CoreModel,
    method: &str,
    u: PyReadonlyArray1<'py, f64>,
    y: PyReadonlyArray2<'py, f64>,
    x0: PyReadonlyArray1<'py, f64>,
    p0: PyReadonlyArray2<'py, f64>,
) -> PyResult<EstimateArrays<'py>> {
    let m = &model.inner;
    let method = method_from(method)?;
    let (u, y, x0, p0) = (slice(&u, "u")?, slice(&y, "y")?, slice(&x0, "x0")?, slice(&p0, "P0")?);
    let rec = py
        .detach(|| {
            let mut rec = Records::new(m.n(), m.p(), u.len());
            core::estimate_into(m, method, u, y, x0, p0, rec.out()).map(|_| rec)
        })
        .map_err(to_py)?;
    Ok(rec.into_py(py))
}

/// A running filter for one-sample-at-a-time use: the model and the filter state.
#[pyclass(module = "sandlash._core")]
struct CoreFilter {
    model: Model,
    filter: Estimator,
}

#[pymethods]
impl CoreFilter {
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

    #[getter]
    fn k(&self) -> usize {
        self.filter.k()
    }
    #[getter]
    fn x<'py>(&self, py: Python<'py>) -> F1<'py> {
        vec1(py, self.filter.x())
    }
    #[getter]
    #[allow(non_snake_case)]
    fn P<'py>(&self, py: Python<'py>) -> F2<'py> {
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
    fn innovation<'py>(&self, py: Python<'py>) -> F1<'py> {
        vec1(py, self.filter.innovation())
    }
    #[getter]
    fn innovation_cov<'py>(&self, py: Python<'py>) -> F2<'py> {
        let p = self.model.p();
        mat(py, self.filter.innovation_cov(), p, p)
    }
}

// ---- online backlash tracking ----

/// The unscented backlash tracker over a whole record: returns (x, P, zone, v, updated,
/// innovation, S, theta, theta_cov) with theta the mean of (d1, d2, m2) at each step
/// (N x 3) and theta_cov its covariance (N x 3 x 3). `theta0` is the prior mean of
/// (d1, d2, m2), `theta_cov0` its covariance (3 x 3), `q_theta` the random-walk
/// variances per step; a parameter with zero prior variance and zero drift is held
/// fixed, and m2 is held fixed unless `track_m2`.
#[pyfunction]
#[allow(clippy::type_complexity, clippy::too_many_arguments)]
fn track<'py>(
    py: Python<'py>,
    model: &CoreModel,
    u: PyReadonlyArray1<'py, f64>,
    y: PyReadonlyArray2<'py, f64>,
    x0: PyReadonlyArray1<'py, f64>,
    p0: PyReadonlyArray2<'py, f64>,
    theta0: [f64; 3],
    theta_cov0: PyReadonlyArray2<'py, f64>,
    q_theta: [f64; 3],
    track_m2: bool,
) -> PyResult<(F2<'py>, F3<'py>, Bound<'py, PyArray1<u8>>, F1<'py>, Bound<'py, PyArray1<bool>>, F2<'py>, F3<'py>, F2<'py>, F3<'py>)> {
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
    let (x, cov, zone, v, updated, innov, s) = rec.into_py(py);
    Ok((
        x,
        cov,
        zone,
        v,
        updated,
        innov,
        s,
        Array2::from_shape_vec((big_n, 3), th).expect("shape").into_pyarray(py),
        Array3::from_shape_vec((big_n, 3, 3), thc).expect("shape").into_pyarray(py),
    ))
}

// ---- particle filters (pf, rbpf) ----

fn particle_method_from(name: &str) -> PyResult<core::ParticleMethod> {
    core::ParticleMethod::from_name(name).ok_or_else(|| PyValueError::new_err(format!("method must be one of 'pf', 'rbpf', got {name:?}")))
}

/// A particle filter over a whole record: returns (x, P, zone, v, updated, innovation,
/// S, ess). `x0` is the prior mean, `l0` a lower-triangular factor of the prior
/// covariance the cloud is drawn from, `lq` a lower-triangular factor of Q.
#[pyfunction]
#[allow(clippy::type_complexity, clippy::too_many_arguments)]
fn particle_estimate<'py>(
    py: Python<'py>,
    model: &CoreModel,
    method: &str,
    u: PyReadonlyArray1<'py, f64>,
    y: PyReadonlyArray2<'py, f64>,
    x0: PyReadonlyArray1<'py, f64>,
    l0: PyReadonlyArray2<'py, f64>,
    lq: PyReadonlyArray2<'py, f64>,
    particles: usize,
    seed: u64,
    ess_threshold: f64,
) -> PyResult<(F2<'py>, F3<'py>, Bound<'py, PyArray1<u8>>, F1<'py>, Bound<'py, PyArray1<bool>>, F2<'py>, F3<'py>, F1<'py>)> {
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
    let (x, cov, zone, v, updated, innov, s) = rec.into_py(py);
    Ok((x, cov, zone, v, updated, innov, s, ess.into_pyarray(py)))
}

/// A running particle filter for one-sample-at-a-time use: the model and the cloud.
/// Its getters have the names of `CoreFilter`'s, plus `ess`.
#[pyclass(module = "sandlash._core")]
struct CoreParticleFilter {
    model: Model,
    filter: core::ParticleFilter,
}

#[pymethods]
impl CoreParticleFilter {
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
    fn k(&self) -> usize {
        self.filter.k()
    }
    #[getter]
    fn particles(&self) -> usize {
        self.filter.particles()
    }
    #[getter]
    fn x<'py>(&self, py: Python<'py>) -> F1<'py> {
        vec1(py, self.filter.x())
    }
    #[getter]
    #[allow(non_snake_case)]
    fn P<'py>(&self, py: Python<'py>) -> F2<'py> {
        let n = self.model.n();
        mat(py, self.filter.cov(), n, n)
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
    fn updated(&self) -> bool {
        self.filter.updated()
    }
    #[getter]
    fn innovation<'py>(&self, py: Python<'py>) -> F1<'py> {
        vec1(py, self.filter.innovation())
    }
    #[getter]
    fn innovation_cov<'py>(&self, py: Python<'py>) -> F2<'py> {
        let p = self.model.p();
        mat(py, self.filter.innovation_cov(), p, p)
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
    fn particle_states<'py>(&self, py: Python<'py>) -> F2<'py> {
        mat(py, self.filter.particle_states(), self.filter.particles(), self.model.n())
    }
    /// The particles' normalised weights, (particles,).
    #[getter]
    fn weights<'py>(&self, py: Python<'py>) -> F1<'py> {
        vec1(py, self.filter.weights())
    }
    /// Indices of the particles the current ones were copied from at the last
    /// resampling (valid when `resampled`).
    #[getter]
    fn ancestors<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<u32>> {
        PyArray1::from_slice(py, self.filter.ancestors())
    }
    /// For rbpf the shared covariance P2 of x2 given a particle (n2 x n2); empty for pf.
    #[getter]
    fn conditional_cov<'py>(&self, py: Python<'py>) -> F1<'py> {
        vec1(py, self.filter.conditional_cov())
    }
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add_class::<CoreModel>()?;
    m.add_class::<CoreFilter>()?;
    m.add_function(wrap_pyfunction!(backlash_apply, m)?)?;
    m.add_function(wrap_pyfunction!(simulate, m)?)?;
    m.add_function(wrap_pyfunction!(clean_output, m)?)?;
    m.add_function(wrap_pyfunction!(estimate, m)?)?;
    m.add("DimensionError", py.get_type::<DimensionError>())?;
    m.add("NonFiniteError", py.get_type::<NonFiniteError>())?;
    m.add("InvalidParameterError", py.get_type::<InvalidParameterError>())?;
    m.add("NumericalError", py.get_type::<NumericalError>())?;
    m.add("MAX_STATES", core::MAX_STATES)?;
    m.add("MAX_OUTPUTS", core::MAX_OUTPUTS)?;
    m.add_class::<CoreParticleFilter>()?;
    m.add_function(wrap_pyfunction!(particle_estimate, m)?)?;
    m.add("MAX_PARTICLES", core::MAX_PARTICLES)?;
    m.add_function(wrap_pyfunction!(track, m)?)?;
    m.add("M2_FLOOR", core::unscented::M2_FLOOR)?;
    Ok(())
}
