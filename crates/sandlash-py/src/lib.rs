//! The Python binding of `sandlash-core`: numpy arrays in and out, core errors mapped to
//! Python exceptions, and results as frozen objects with named fields. No mathematics
//! lives here; the long loops run with the GIL released. `python/sandlash/_core.pyi`
//! is the typed description of everything this module defines (tests/test_stub.py
//! keeps the two in step).

use numpy::ndarray::{Array1, Array2, Array3, Array4};
use numpy::{IntoPyArray, PyArray1, PyArrayMethods, PyArray2, PyArray3, PyArray4, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArrayDyn,
            PyUntypedArrayMethods};
use pyo3::create_exception;
use pyo3::exceptions::{PyArithmeticError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyTuple};
use sandlash_core::{self as core, Backlash, Error, Estimator, FilterState, Method, Model, ModelSpec, Zone};
use serde::{Deserialize, Serialize};
use std::sync::{Mutex, MutexGuard, TryLockError};

// The binding is the f64 build: numpy's float64 arrays go to the core as they are.
// The core's `f32` feature is for firmware builds of sandlash-ffi only.
const _: () = assert!(std::mem::size_of::<core::Real>() == 8, "sandlash-py needs sandlash-core without its f32 feature");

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

/// A chunk's error at the record's step: a divergence at the chunk's step i is at
/// step `k0 + i` of the whole run (the chunk starts at step `k0`).
fn from_step(e: Error, k0: usize) -> Error {
    match e {
        Error::Diverged { run, quantity, step, overflow, radius } => {
            Error::Diverged { run, quantity, step: step + k0, overflow, radius }
        }
        other => other,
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

/// The description a core `Model` was built from, owned: what a checkpoint stores to
/// rebuild the model (bit for bit: `Model::new` is deterministic) and to compare it
/// with the model a checkpoint is loaded for.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct OwnedSpec {
    n1: usize,
    n2: usize,
    p: usize,
    p1: usize,
    a11: Vec<f64>,
    b11: Vec<f64>,
    c1: Vec<f64>,
    backlash: (f64, f64, f64, f64, f64),
    a22: Vec<f64>,
    b22: Vec<f64>,
    cy1: Vec<f64>,
    c2: Vec<f64>,
    offset: Vec<f64>,
    q: Vec<f64>,
    r: Vec<f64>,
}

impl OwnedSpec {
    fn build(&self) -> Result<Model, Error> {
        let (m1, m2, d1, d2, v0) = self.backlash;
        Model::new(&ModelSpec {
            n1: self.n1,
            n2: self.n2,
            p: self.p,
            p1: self.p1,
            a11: &self.a11,
            b11: &self.b11,
            c1: &self.c1,
            backlash: Backlash { m1, m2, d1, d2, v0 },
            a22: &self.a22,
            b22: &self.b22,
            cy1: &self.cy1,
            c2: &self.c2,
            offset: &self.offset,
            q: &self.q,
            r: &self.r,
        })
    }

    /// The first field in which `other` differs (bit for bit), or None.
    fn differs(&self, other: &OwnedSpec) -> Option<&'static str> {
        let same = |a: &[f64], b: &[f64]| a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits());
        let bl = |b: (f64, f64, f64, f64, f64)| [b.0, b.1, b.2, b.3, b.4];
        if (self.n1, self.n2, self.p, self.p1) != (other.n1, other.n2, other.p, other.p1) {
            return Some("the dimensions (n1, n2, p, p1)");
        }
        let (bs, bo) = (bl(self.backlash), bl(other.backlash));
        let fields: [(&'static str, &[f64], &[f64]); 11] = [
            ("A11", &self.a11, &other.a11),
            ("B11", &self.b11, &other.b11),
            ("C1", &self.c1, &other.c1),
            ("A22", &self.a22, &other.a22),
            ("B22", &self.b22, &other.b22),
            ("Cy1", &self.cy1, &other.cy1),
            ("C2", &self.c2, &other.c2),
            ("the output offset", &self.offset, &other.offset),
            ("Q", &self.q, &other.q),
            ("R", &self.r, &other.r),
            ("the backlash (m1, m2, d1, d2, v0)", &bs, &bo),
        ];
        let first = fields.iter().find(|(_, a, b)| !same(a, b)).map(|(name, _, _)| *name);
        first
    }
}

/// A checked sandwich system with its switched model (core `Model`), and the
/// description it was built from (for pickling and checkpoints).
#[pyclass(frozen, module = "sandlash._core")]
struct CoreModel {
    inner: Model,
    spec: OwnedSpec,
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
    /// `cy1` (p1 x n1, the rows of the outputs over L1's state, listed first) and
    /// `offset` (p values, y = C x + c + e) are optional: none and zeros, the paper's
    /// case. p = p1 + the rows of `c2`.
    #[new]
    #[pyo3(signature = (a11, b11, c1, backlash, a22, b22, c2, q, r, cy1=None, offset=None))]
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
        cy1: Option<PyReadonlyArray2<'_, f64>>,
        offset: Option<PyReadonlyArray1<'_, f64>>,
    ) -> PyResult<Self> {
        let n1 = a11.shape()[0];
        let cy1 = match &cy1 {
            Some(a) => {
                if a.shape()[1] != n1 && a.shape()[0] > 0 {
                    return Err(to_py(Error::Dimension { field: "Cy1", expected: n1, got: a.shape()[1] }));
                }
                (a.shape()[0], slice(a, "Cy1")?.to_vec())
            }
            None => (0, Vec::new()),
        };
        let (p1, p) = (cy1.0, cy1.0 + c2.shape()[0]);
        let offset = match &offset {
            Some(a) => slice(a, "offset")?.to_vec(),
            None => vec![0.0; p],
        };
        let owned = OwnedSpec {
            n1,
            n2: a22.shape()[0],
            p,
            p1,
            a11: slice(&a11, "A11")?.to_vec(),
            b11: slice(&b11, "B11")?.to_vec(),
            c1: slice(&c1, "C1")?.to_vec(),
            backlash,
            a22: slice(&a22, "A22")?.to_vec(),
            b22: slice(&b22, "B22")?.to_vec(),
            cy1: cy1.1,
            c2: slice(&c2, "C2")?.to_vec(),
            offset,
            q: slice(&q, "Q")?.to_vec(),
            r: slice(&r, "R")?.to_vec(),
        };
        let inner = owned.build().map_err(to_py)?;
        Ok(CoreModel { inner, spec: owned })
    }

    /// Pickles as the constructor's arguments (the model is rebuilt from them, bit for
    /// bit).
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyTuple>> {
        let py = slf.py();
        let s = &slf.get().spec;
        let (n1, n2, p, p1) = (s.n1, s.n2, s.p, s.p1);
        let args = (
            mat(py, &s.a11, n1, n1),
            vec1(py, &s.b11),
            vec1(py, &s.c1),
            s.backlash,
            mat(py, &s.a22, n2, n2),
            vec1(py, &s.b22),
            mat(py, &s.c2, p - p1, n2),
            mat(py, &s.q, n1 + n2, n1 + n2),
            mat(py, &s.r, p, p),
            mat(py, &s.cy1, p1, n1),
            vec1(py, &s.offset),
        );
        (slf.get_type(), args).into_pyobject(py)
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
    end: Py<SimulationState>,
}

/// Where a simulation stands between two steps (core `SimState`): x(k) of the noisy
/// system and of its clean twin, and the backlash memory each steps from, o(k-1) and
/// v(k-1) (o NaN before the first step: then o(-1) = o(0)). A simulation's `end` is the
/// state to continue from; `simulate_from` continues it.
#[pyclass(frozen, get_all, module = "sandlash._core")]
struct SimulationState {
    x: F1,
    x_clean: F1,
    o_prev: f64,
    v_prev: f64,
    o_prev_clean: f64,
    v_prev_clean: f64,
}

#[pymethods]
impl SimulationState {
    #[new]
    fn new(py: Python<'_>, x: PyReadonlyArray1<'_, f64>, x_clean: PyReadonlyArray1<'_, f64>, o_prev: f64, v_prev: f64,
           o_prev_clean: f64, v_prev_clean: f64) -> PyResult<Self> {
        Ok(SimulationState {
            x: vec1(py, slice(&x, "x")?).unbind(),
            x_clean: vec1(py, slice(&x_clean, "x_clean")?).unbind(),
            o_prev,
            v_prev,
            o_prev_clean,
            v_prev_clean,
        })
    }
}

impl SimulationState {
    fn from_core(py: Python<'_>, s: &core::SimState, n: usize) -> SimulationState {
        SimulationState {
            x: vec1(py, &s.x[..n]).unbind(),
            x_clean: vec1(py, &s.x_clean[..n]).unbind(),
            o_prev: s.o_prev,
            v_prev: s.v_prev,
            o_prev_clean: s.o_prev_clean,
            v_prev_clean: s.v_prev_clean,
        }
    }

    fn to_core(&self, py: Python<'_>, m: &Model) -> PyResult<core::SimState> {
        let x = self.x.bind(py).readonly();
        let xc = self.x_clean.bind(py).readonly();
        core::SimState::new(m, slice(&x, "start.x")?, slice(&xc, "start.x_clean")?, self.o_prev, self.v_prev, self.o_prev_clean,
                            self.v_prev_clean)
            .map_err(to_py)
    }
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

    fn into_py(self, py: Python<'_>, end: &core::SimState) -> PyResult<SimulateResult> {
        let (n, p, big_n) = (self.n, self.p, self.big_n);
        Ok(SimulateResult {
            end: Py::new(py, SimulationState::from_core(py, end, n))?,
            x: own2(py, self.x, big_n, n),
            y: own2(py, self.y, big_n, p),
            x_clean: own2(py, self.xc, big_n, n),
            y_clean: own2(py, self.yc, big_n, p),
            o: self.o.into_pyarray(py).unbind(),
            v: self.v.into_pyarray(py).unbind(),
            zone: self.zone.into_pyarray(py).unbind(),
        })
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
    let mut state = core::SimState::start(m, x0).map_err(to_py)?;
    let buf = py
        .detach(|| {
            let mut buf = SimBuffers::new(m.n(), m.p(), u.len());
            core::simulate_from_into(m, u, &mut state, w, r, buf.out()).map(|_| buf)
        })
        .map_err(to_py)?;
    buf.into_py(py, &state)
}

/// [`simulate`] from where `start` stands (a previous result's `end`) instead of from
/// x0 at k = 0; the result's `end` is the state to continue from.
#[pyfunction]
#[pyo3(signature = (model, u, start, w, r, k0=0))]
fn simulate_from(
    py: Python<'_>,
    model: &CoreModel,
    u: PyReadonlyArray1<'_, f64>,
    start: &SimulationState,
    w: PyReadonlyArray2<'_, f64>,
    r: PyReadonlyArray2<'_, f64>,
    k0: usize,
) -> PyResult<SimulateResult> {
    let m = &model.inner;
    let (u, w, r) = (slice(&u, "u")?, slice(&w, "w")?, slice(&r, "r")?);
    let mut state = start.to_core(py, m)?;
    let buf = py
        .detach(|| {
            let mut buf = SimBuffers::new(m.n(), m.p(), u.len());
            core::simulate_from_into(m, u, &mut state, w, r, buf.out()).map(|_| buf)
        })
        .map_err(|e| to_py(from_step(e, k0)))?;
    buf.into_py(py, &state)
}

/// [`simulate_wear`] from where `start` stands; the result's `end` is the state to
/// continue from.
#[pyfunction]
#[allow(clippy::too_many_arguments)]
#[pyo3(signature = (model, u, start, w, r, d1, d2, k0=0))]
fn simulate_wear_from(
    py: Python<'_>,
    model: &CoreModel,
    u: PyReadonlyArray1<'_, f64>,
    start: &SimulationState,
    w: PyReadonlyArray2<'_, f64>,
    r: PyReadonlyArray2<'_, f64>,
    d1: PyReadonlyArray1<'_, f64>,
    d2: PyReadonlyArray1<'_, f64>,
    k0: usize,
) -> PyResult<SimulateResult> {
    let m = &model.inner;
    let (u, w, r) = (slice(&u, "u")?, slice(&w, "w")?, slice(&r, "r")?);
    let wear = core::Wear { d1: slice(&d1, "d1")?, d2: slice(&d2, "d2")? };
    let mut state = start.to_core(py, m)?;
    let buf = py
        .detach(|| {
            let mut buf = SimBuffers::new(m.n(), m.p(), u.len());
            core::simulate_wear_from_into(m, u, &mut state, w, r, wear, buf.out()).map(|_| buf)
        })
        .map_err(|e| to_py(from_step(e, k0)))?;
    buf.into_py(py, &state)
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
    let mut state = core::SimState::start(m, x0).map_err(to_py)?;
    let buf = py
        .detach(|| {
            let mut buf = SimBuffers::new(m.n(), m.p(), u.len());
            core::simulate_wear_from_into(m, u, &mut state, w, r, wear, buf.out()).map(|_| buf)
        })
        .map_err(to_py)?;
    buf.into_py(py, &state)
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

    /// One row: the current state of a running filter.
    fn of(f: &dyn FilterState, n: usize, p: usize) -> Records {
        let mut rec = Records::new(n, p, 1);
        rec.x.copy_from_slice(f.x());
        f.cov_into(&mut rec.cov);
        rec.zone[0] = f.zone();
        rec.v[0] = f.v();
        rec.updated[0] = f.updated() as u8;
        rec.innov.copy_from_slice(f.innovation());
        rec.s.copy_from_slice(f.innovation_cov());
        rec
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

// ---- identification: the ukf's innovations alone, and forward-mode sensitivities ----

/// e(k) (N, p), S(k) (N, p, p) and whether y(k) was used (N,) of the ukf over a record,
/// without the states and covariances: the same numbers as `estimate(model, "ukf", ..)`.
#[pyfunction]
fn ukf_innovations<'py>(
    py: Python<'py>,
    model: &CoreModel,
    u: PyReadonlyArray1<'py, f64>,
    y: PyReadonlyArray2<'py, f64>,
    x0: PyReadonlyArray1<'py, f64>,
    p0: PyReadonlyArray2<'py, f64>,
) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray3<f64>>, Bound<'py, PyArray1<bool>>)> {
    let m = &model.inner;
    let (u, y, x0, p0) = (slice(&u, "u")?, slice(&y, "y")?, slice(&x0, "x0")?, slice(&p0, "P0")?);
    let (p, big_n) = (m.p(), u.len());
    let (e, s, upd) = py
        .detach(|| {
            let (mut e, mut s, mut upd) = (vec![0.0; big_n * p], vec![0.0; big_n * p * p], vec![0u8; big_n]);
            core::ukf_innovations_into(m, u, y, x0, p0, &mut e, &mut s, &mut upd).map(|_| (e, s, upd))
        })
        .map_err(to_py)?;
    let updated: Vec<bool> = upd.into_iter().map(|b| b != 0).collect();
    Ok((Array2::from_shape_vec((big_n, p), e).expect("shape").into_pyarray(py),
        Array3::from_shape_vec((big_n, p, p), s).expect("shape").into_pyarray(py),
        Array1::from_vec(updated).into_pyarray(py)))
}

/// The derivatives of a model's entries along some directions, as the 11 arrays the
/// stub names (each with the direction as its first axis), borrowed.
struct TangentArrays<'py> {
    arrays: Vec<PyReadonlyArrayDyn<'py, f64>>,
}

const TANGENT_NAMES: [&str; 11] = ["da11", "db11", "dc1", "dbacklash", "da22", "db22", "dc", "dq", "dr", "dx0", "dp0"];

impl<'py> TangentArrays<'py> {
    fn new(tangents: &Bound<'py, PyTuple>) -> PyResult<Self> {
        if tangents.len() != TANGENT_NAMES.len() {
            return Err(DimensionError::new_err(format!("tangents must be a tuple of {} arrays ({}), got {}",
                                                       TANGENT_NAMES.len(), TANGENT_NAMES.join(", "), tangents.len())));
        }
        let mut arrays = Vec::with_capacity(TANGENT_NAMES.len());
        for (i, item) in tangents.iter().enumerate() {
            let a: PyReadonlyArrayDyn<'py, f64> = item.extract().map_err(|_| {
                DimensionError::new_err(format!("tangent {} must be a float64 array", TANGENT_NAMES[i]))
            })?;
            arrays.push(a);
        }
        Ok(TangentArrays { arrays })
    }

    fn view(&self, dirs: usize) -> PyResult<core::Tangents<'_>> {
        let s: Vec<&[f64]> = self.arrays.iter().zip(TANGENT_NAMES).map(|(a, n)| slice(a, n)).collect::<PyResult<_>>()?;
        Ok(core::Tangents { dirs, a11: s[0], b11: s[1], c1: s[2], backlash: s[3], a22: s[4], b22: s[5], c: s[6], q: s[7],
                            r: s[8], x0: s[9], p0: s[10] })
    }

    /// The number of directions: the first axis of dbacklash (dirs x 5).
    fn dirs(&self) -> usize {
        self.arrays[3].shape().first().copied().unwrap_or(0)
    }
}

/// The ukf's e (N, p), S (N, p, p), their derivatives along the directions of
/// `tangents` (N, p, dirs) and (N, p, p, dirs), and whether y(k) was used (N,).
#[pyfunction]
#[allow(clippy::type_complexity)]
fn ukf_tangent<'py>(
    py: Python<'py>,
    model: &CoreModel,
    u: PyReadonlyArray1<'py, f64>,
    y: PyReadonlyArray2<'py, f64>,
    x0: PyReadonlyArray1<'py, f64>,
    p0: PyReadonlyArray2<'py, f64>,
    tangents: &Bound<'py, PyTuple>,
) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray3<f64>>, Bound<'py, PyArray3<f64>>, Bound<'py, PyArray4<f64>>,
               Bound<'py, PyArray1<bool>>)> {
    let m = &model.inner;
    let ta = TangentArrays::new(tangents)?;
    let d = ta.dirs();
    let t = ta.view(d)?;
    let (u, y, x0, p0) = (slice(&u, "u")?, slice(&y, "y")?, slice(&x0, "x0")?, slice(&p0, "P0")?);
    let (p, big_n) = (m.p(), u.len());
    let (e, s, de, ds, upd) = py
        .detach(|| {
            let mut e = vec![0.0; big_n * p];
            let mut s = vec![0.0; big_n * p * p];
            let mut de = vec![0.0; big_n * p * d];
            let mut ds = vec![0.0; big_n * p * p * d];
            let mut upd = vec![0u8; big_n];
            let out = core::TangentOut { e: &mut e, s: &mut s, de: &mut de, ds: &mut ds, updated: &mut upd };
            core::ukf_tangent_into(m, &t, u, y, x0, p0, out).map(|_| (e, s, de, ds, upd))
        })
        .map_err(to_py)?;
    let updated: Vec<bool> = upd.into_iter().map(|b| b != 0).collect();
    Ok((Array2::from_shape_vec((big_n, p), e).expect("shape").into_pyarray(py),
        Array3::from_shape_vec((big_n, p, p), s).expect("shape").into_pyarray(py),
        Array3::from_shape_vec((big_n, p, d), de).expect("shape").into_pyarray(py),
        Array4::from_shape_vec((big_n, p, p, d), ds).expect("shape").into_pyarray(py),
        Array1::from_vec(updated).into_pyarray(py)))
}

/// The clean output (N, p) from x0 and its derivatives (N, p, dirs) along the
/// directions of `tangents` (their dq, dr, dp0 unused).
#[pyfunction]
fn clean_output_tangent<'py>(
    py: Python<'py>,
    model: &CoreModel,
    u: PyReadonlyArray1<'py, f64>,
    x0: PyReadonlyArray1<'py, f64>,
    tangents: &Bound<'py, PyTuple>,
) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray3<f64>>)> {
    let m = &model.inner;
    let ta = TangentArrays::new(tangents)?;
    let d = ta.dirs();
    let t = ta.view(d)?;
    let (u, x0) = (slice(&u, "u")?, slice(&x0, "x0")?);
    let (p, big_n) = (m.p(), u.len());
    let (y, dy) = py
        .detach(|| {
            let (mut y, mut dy) = (vec![0.0; big_n * p], vec![0.0; big_n * p * d]);
            core::clean_output_tangent_into(m, &t, u, x0, &mut y, &mut dy).map(|_| (y, dy))
        })
        .map_err(to_py)?;
    Ok((Array2::from_shape_vec((big_n, p), y).expect("shape").into_pyarray(py),
        Array3::from_shape_vec((big_n, p, d), dy).expect("shape").into_pyarray(py)))
}

// ---- streaming filters: state behind a lock, chunk runs, checkpoints ----

/// The marker every checkpoint starts with.
const MAGIC: &[u8; 20] = b"sandlash checkpoint\n";
/// The checkpoint format this build writes and reads: bump it whenever a running
/// filter's fields (of any method) change, since the payload is their serde encoding.
const FORMAT_VERSION: u32 = 2;
const KIND_KALMAN: u8 = 1;
const KIND_PARTICLE: u8 = 2;
const KIND_TRACKER: u8 = 3;

fn kind_name(kind: u8) -> &'static str {
    match kind {
        KIND_KALMAN => "a Kalman-type filter (mkf, skf, kf, ukf)",
        KIND_PARTICLE => "a particle filter (pf, rbpf)",
        KIND_TRACKER => "a backlash tracker",
        _ => "an unknown kind of state",
    }
}

/// FNV-1a, 64 bits: the checksum of a checkpoint (it catches corruption, not tampering).
fn fnv1a(data: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in data {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// A checkpoint: the marker, the format version (u32 LE), the kind (u8), the length of
/// the payload (u64 LE), the payload (postcard encoding of the model's description and
/// the running filter's whole state, scratch included), then the FNV-1a checksum of
/// everything before it (u64 LE).
fn encode<T: Serialize>(kind: u8, spec: &OwnedSpec, state: &T) -> PyResult<Vec<u8>> {
    let payload = postcard::to_stdvec(&(spec, state)).map_err(|e| PyRuntimeError::new_err(format!("could not encode the state: {e}")))?;
    let mut out = Vec::with_capacity(MAGIC.len() + 21 + payload.len());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    out.push(kind);
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(&payload);
    let sum = fnv1a(&out);
    out.extend_from_slice(&sum.to_le_bytes());
    Ok(out)
}

/// The kind and the payload of a checkpoint, or why it is not a valid one.
fn open_envelope(data: &[u8]) -> Result<(u8, &[u8]), String> {
    let head = MAGIC.len() + 4 + 1 + 8;
    if data.len() < MAGIC.len() || &data[..MAGIC.len()] != MAGIC {
        return Err("is not a sandlash checkpoint (it does not start with the checkpoint marker)".into());
    }
    if data.len() < head + 8 {
        return Err(format!("is truncated ({} bytes, shorter than a checkpoint's header)", data.len()));
    }
    let version = u32::from_le_bytes(data[MAGIC.len()..MAGIC.len() + 4].try_into().expect("4 bytes"));
    if version != FORMAT_VERSION {
        return Err(format!("has format version {version}; this sandlash reads version {FORMAT_VERSION}"));
    }
    let kind = data[MAGIC.len() + 4];
    let len = u64::from_le_bytes(data[MAGIC.len() + 5..head].try_into().expect("8 bytes"));
    let want = (head as u64).checked_add(len).and_then(|v| v.checked_add(8));
    if want != Some(data.len() as u64) {
        return Err(format!("is truncated or has trailing bytes ({} bytes, its header says {})", data.len(),
                           want.map_or("more than can be addressed".to_string(), |w| w.to_string())));
    }
    let body = data.len() - 8;
    let sum = u64::from_le_bytes(data[body..].try_into().expect("8 bytes"));
    if sum != fnv1a(&data[..body]) {
        return Err("is corrupted (its checksum does not match its contents)".into());
    }
    Ok((kind, &data[head..body]))
}

/// A running filter that can say whether a decoded state fits its model.
trait Fits {
    fn fits(&self, m: &Model) -> bool;
}

impl Fits for Estimator {
    fn fits(&self, m: &Model) -> bool {
        Estimator::fits(self, m)
    }
}

impl Fits for core::ParticleFilter {
    fn fits(&self, m: &Model) -> bool {
        core::ParticleFilter::fits(self, m)
    }
}

impl Fits for core::Tracker {
    fn fits(&self, m: &Model) -> bool {
        core::Tracker::fits(self, m)
    }
}

/// The model description and the state of a checkpoint of `kind`, the model rebuilt,
/// the state checked to fit it, and (when `expect` is given) the model checked to be
/// that one.
fn decode<T: for<'de> Deserialize<'de> + Fits>(data: &[u8], kind: u8, expect: Option<&CoreModel>) -> PyResult<(Model, OwnedSpec, T)> {
    let bad = |msg: String| PyValueError::new_err(format!("checkpoint {msg}"));
    let (got, payload) = open_envelope(data).map_err(bad)?;
    if got != kind {
        return Err(bad(format!("holds {}, not {}", kind_name(got), kind_name(kind))));
    }
    let (spec, state): (OwnedSpec, T) = postcard::from_bytes(payload).map_err(|e| bad(format!("is corrupted (its state does not decode: {e})")))?;
    let model = spec.build().map_err(|e| bad(format!("holds an invalid model ({e})")))?;
    if !state.fits(&model) {
        return Err(bad("is corrupted (its state does not fit its model: the dimensions or the buffer sizes disagree)".into()));
    }
    if let Some(m) = expect {
        if let Some(field) = spec.differs(&m.spec) {
            return Err(bad(format!("was made for another model: {field} differs")));
        }
    }
    Ok((model, spec, state))
}

/// Locks a streaming object's state for one call; another thread holding it is an
/// error that says so (never a wait, never a race).
fn lock<'a, T>(m: &'a Mutex<T>, what: &str) -> PyResult<MutexGuard<'a, T>> {
    m.try_lock().map_err(|e| match e {
        TryLockError::WouldBlock => PyRuntimeError::new_err(format!(
            "{what} is in use by another thread: one filter is stepped, run, read and copied by one thread at a time \
             (give each thread its own copy, copy.deepcopy)")),
        TryLockError::Poisoned(_) => PyRuntimeError::new_err(format!("{what} is unusable: a call on it panicked")),
    })
}

/// What a streaming object holds behind its lock: the model (and its description) and
/// the running filter.
#[derive(Clone)]
struct Running<F> {
    model: Model,
    spec: OwnedSpec,
    filter: F,
}

/// The `#[pymethods]` of a streaming class (a struct with `state: Mutex<Running<F>>`,
/// `what: String` naming it in errors, and the checkpoint kind `$kind`): the class's
/// own methods as given, plus what every running filter has, written once for the
/// three classes: the getters, the checkpoint bytes, pickling and copying.
macro_rules! streaming_methods {
    ($ty:ident, $kind:expr, $($own:tt)*) => {
        impl $ty {
            fn lock(&self) -> PyResult<MutexGuard<'_, Running<<$ty as HasFilter>::F>>> {
                lock(&self.state, &self.what)
            }
            fn wrap(r: Running<<$ty as HasFilter>::F>, what: String) -> $ty {
                $ty { state: Mutex::new(r), what }
            }
        }

        #[pymethods]
        impl $ty {
            $($own)*

            #[getter]
            fn k(&self) -> PyResult<usize> {
                Ok(self.lock()?.filter.k())
            }
            #[getter]
            fn x<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
                Ok(vec1(py, self.lock()?.filter.x()))
            }
            #[getter]
            #[allow(non_snake_case)]
            fn P<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
                let g = self.lock()?;
                let n = g.model.n();
                let mut cov = vec![0.0; n * n];
                g.filter.cov_into(&mut cov);
                Ok(mat(py, &cov, n, n))
            }
            #[getter]
            fn zone(&self) -> PyResult<u8> {
                Ok(self.lock()?.filter.zone())
            }
            #[getter]
            fn v(&self) -> PyResult<f64> {
                Ok(self.lock()?.filter.v())
            }
            #[getter]
            fn o(&self) -> PyResult<f64> {
                Ok(self.lock()?.filter.o())
            }
            #[getter]
            fn updated(&self) -> PyResult<bool> {
                Ok(self.lock()?.filter.updated())
            }
            #[getter]
            fn innovation<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
                Ok(vec1(py, self.lock()?.filter.innovation()))
            }
            #[getter]
            fn innovation_cov<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
                let g = self.lock()?;
                let p = g.model.p();
                Ok(mat(py, g.filter.innovation_cov(), p, p))
            }
            /// The whole state as a checkpoint (bytes): the model's description and the
            /// running filter's every field; `restore` makes it a filter again.
            fn checkpoint<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyBytes>> {
                let g = self.lock()?;
                let data = encode($kind, &g.spec, &g.filter)?;
                Ok(PyBytes::new(py, &data))
            }
            /// Pickles as its checkpoint.
            fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyAny>, (Bound<'py, PyBytes>,))> {
                let restore = PyModule::import(py, "sandlash._core")?.getattr("restore")?;
                Ok((restore, (self.checkpoint(py)?,)))
            }
            /// A copy with its own state (stepping it leaves this one as it is).
            fn __copy__(&self) -> PyResult<$ty> {
                let g = self.lock()?;
                Ok($ty::wrap((*g).clone(), self.what.clone()))
            }
            /// The same as `__copy__`: the state holds no Python objects.
            fn __deepcopy__(&self, _memo: &Bound<'_, PyAny>) -> PyResult<$ty> {
                self.__copy__()
            }
        }
    };
}

/// The running filter type of a streaming class.
trait HasFilter {
    type F;
}

/// A running filter for one-sample-at-a-time or chunked use: the model and the filter
/// state, behind a lock.
#[pyclass(frozen, module = "sandlash._core")]
struct CoreFilter {
    state: Mutex<Running<Estimator>>,
    what: String,
}

impl HasFilter for CoreFilter {
    type F = Estimator;
}

fn method_name(m: Method) -> &'static str {
    match m {
        Method::Mkf => "mkf",
        Method::Skf => "skf",
        Method::Kf => "kf",
        Method::Ukf => "ukf",
    }
}

fn filter_what(method: &str) -> String {
    format!("this StreamingFilter (method {method:?})")
}

streaming_methods! {
CoreFilter, KIND_KALMAN,
    #[new]
    fn new(model: &CoreModel, method: &str, x0: PyReadonlyArray1<'_, f64>, p0: PyReadonlyArray2<'_, f64>) -> PyResult<Self> {
        let method = method_from(method)?;
        let filter = Estimator::new(&model.inner, method, slice(&x0, "x0")?, slice(&p0, "P0")?).map_err(to_py)?;
        let r = Running { model: model.inner.clone(), spec: model.spec.clone(), filter };
        Ok(CoreFilter::wrap(r, filter_what(method_name(method))))
    }

    /// One step with u(k) and y(k+1); returns whether the update was applied.
    fn step(&self, u: f64, y: PyReadonlyArray1<'_, f64>) -> PyResult<bool> {
        let y = slice(&y, "y")?;
        let mut g = self.lock()?;
        let r = &mut *g;
        r.filter.step(&r.model, u, y).map_err(to_py)
    }

    /// The current time k and the estimate at k as one row, read under one lock.
    fn current(&self, py: Python<'_>) -> PyResult<(usize, EstimateResult)> {
        let g = self.lock()?;
        Ok((g.filter.k(), Records::of(&g.filter, g.model.n(), g.model.p()).into_py(py, None)))
    }

    /// One step with u(k) and y(k+1), then the new k and the estimate at k as one row,
    /// all under one lock (no other thread's call comes between).
    fn step_state(&self, py: Python<'_>, u: f64, y: PyReadonlyArray1<'_, f64>) -> PyResult<(usize, EstimateResult)> {
        let y = slice(&y, "y")?;
        let mut g = self.lock()?;
        let r = &mut *g;
        r.filter.step(&r.model, u, y).map_err(to_py)?;
        Ok((r.filter.k(), Records::of(&r.filter, r.model.n(), r.model.p()).into_py(py, None)))
    }

    /// A chunk of N steps (u: N, y: N x p): row i of the result is the state after the
    /// step with u[i] and y[i]. Runs with the GIL released.
    fn run(&self, py: Python<'_>, u: PyReadonlyArray1<'_, f64>, y: PyReadonlyArray2<'_, f64>) -> PyResult<EstimateResult> {
        let (u, y) = (slice(&u, "u")?, slice(&y, "y")?);
        let mut g = self.lock()?;
        let r = &mut *g;
        let rec = py
            .detach(|| {
                let mut rec = Records::new(r.model.n(), r.model.p(), u.len());
                r.filter.run_into(&r.model, u, y, rec.out()).map(|_| rec)
            })
            .map_err(to_py)?;
        Ok(rec.into_py(py, None))
    }

    /// The method's name.
    #[getter]
    fn method(&self) -> PyResult<&'static str> {
        Ok(method_name(self.lock()?.filter.method()))
    }
}

/// What a checkpoint holds, after checking its marker, format version and checksum:
/// "filter" (any of the six methods) or "tracker".
#[pyfunction]
fn checkpoint_kind(data: &[u8]) -> PyResult<&'static str> {
    let (kind, _) = open_envelope(data).map_err(|m| PyValueError::new_err(format!("checkpoint {m}")))?;
    match kind {
        KIND_KALMAN | KIND_PARTICLE => Ok("filter"),
        KIND_TRACKER => Ok("tracker"),
        other => Err(PyValueError::new_err(format!("checkpoint holds {} (kind {other})", kind_name(other)))),
    }
}

/// A filter, particle filter or tracker from its checkpoint (what `checkpoint()`
/// returned); with `model` given, checked to have been made for that model.
#[pyfunction]
#[pyo3(signature = (data, model=None))]
fn restore<'py>(py: Python<'py>, data: &[u8], model: Option<&CoreModel>) -> PyResult<Bound<'py, PyAny>> {
    let (kind, _) = open_envelope(data).map_err(|m| PyValueError::new_err(format!("checkpoint {m}")))?;
    match kind {
        KIND_KALMAN => {
            let (model, spec, filter): (Model, OwnedSpec, Estimator) = decode(data, kind, model)?;
            let what = filter_what(method_name(filter.method()));
            Ok(Bound::new(py, CoreFilter::wrap(Running { model, spec, filter }, what))?.into_any())
        }
        KIND_PARTICLE => {
            let (model, spec, filter): (Model, OwnedSpec, core::ParticleFilter) = decode(data, kind, model)?;
            let what = filter_what(particle_method_name(filter.method()));
            Ok(Bound::new(py, CoreParticleFilter::wrap(Running { model, spec, filter }, what))?.into_any())
        }
        KIND_TRACKER => {
            let (model, spec, filter): (Model, OwnedSpec, core::Tracker) = decode(data, kind, model)?;
            Ok(Bound::new(py, CoreTracker::wrap(Running { model, spec, filter }, TRACKER_WHAT.to_string()))?.into_any())
        }
        other => Err(PyValueError::new_err(format!("checkpoint holds {} (kind {other})", kind_name(other)))),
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
    let theta_cov = theta_cov_from(&theta_cov0)?;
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
    Ok(track_result(py, rec, th, thc, big_n))
}

fn theta_cov_from(theta_cov0: &PyReadonlyArray2<'_, f64>) -> PyResult<[f64; 9]> {
    let tc = slice(theta_cov0, "theta_cov0")?;
    if tc.len() != 9 {
        return Err(DimensionError::new_err(format!("theta_cov0 has {} entries, expected 9 (3 x 3)", tc.len())));
    }
    let mut theta_cov = [0.0; 9];
    theta_cov.copy_from_slice(tc);
    Ok(theta_cov)
}

const TRACKER_WHAT: &str = "this StreamingTracker";

/// A running backlash tracker for one-sample-at-a-time or chunked use (the arguments
/// of [`track`] without the record), behind a lock.
#[pyclass(frozen, module = "sandlash._core")]
struct CoreTracker {
    state: Mutex<Running<core::Tracker>>,
    what: String,
}

impl HasFilter for CoreTracker {
    type F = core::Tracker;
}

streaming_methods! {
CoreTracker, KIND_TRACKER,
    #[new]
    #[allow(clippy::too_many_arguments)]
    fn new(
        model: &CoreModel,
        x0: PyReadonlyArray1<'_, f64>,
        p0: PyReadonlyArray2<'_, f64>,
        theta0: [f64; 3],
        theta_cov0: PyReadonlyArray2<'_, f64>,
        q_theta: [f64; 3],
        track_m2: bool,
    ) -> PyResult<Self> {
        let theta_cov = theta_cov_from(&theta_cov0)?;
        let cfg = core::TrackConfig { x0: slice(&x0, "x0")?, p0: slice(&p0, "P0")?, theta0, theta_cov0: theta_cov, q_theta, track_m2 };
        let filter = core::Tracker::new(&model.inner, &cfg).map_err(to_py)?;
        let r = Running { model: model.inner.clone(), spec: model.spec.clone(), filter };
        Ok(CoreTracker::wrap(r, TRACKER_WHAT.to_string()))
    }

    /// One step with u(k) and y(k+1); returns whether the update was applied.
    fn step(&self, u: f64, y: PyReadonlyArray1<'_, f64>) -> PyResult<bool> {
        let y = slice(&y, "y")?;
        let mut g = self.lock()?;
        let r = &mut *g;
        r.filter.step(&r.model, u, y).map_err(to_py)
    }

    /// The current time k and the estimate at k (with the parameters) as one row, read
    /// under one lock.
    fn current(&self, py: Python<'_>) -> PyResult<(usize, TrackResult)> {
        let g = self.lock()?;
        let rec = Records::of(&g.filter, g.model.n(), g.model.p());
        Ok((g.filter.k(), track_result(py, rec, g.filter.theta().to_vec(), g.filter.theta_cov().to_vec(), 1)))
    }

    /// A chunk of N steps (u: N, y: N x p): row i of the result is the state after the
    /// step with u[i] and y[i]. Runs with the GIL released.
    fn run(&self, py: Python<'_>, u: PyReadonlyArray1<'_, f64>, y: PyReadonlyArray2<'_, f64>) -> PyResult<TrackResult> {
        let (u, y) = (slice(&u, "u")?, slice(&y, "y")?);
        let big_n = u.len();
        let mut g = self.lock()?;
        let r = &mut *g;
        let (rec, th, thc) = py
            .detach(|| {
                let mut rec = Records::new(r.model.n(), r.model.p(), big_n);
                let mut th = vec![0.0; big_n * 3];
                let mut thc = vec![0.0; big_n * 9];
                let out = core::TrackOut { est: rec.out(), theta: &mut th, theta_cov: &mut thc };
                r.filter.run_into(&r.model, u, y, out).map(|_| (rec, th, thc))
            })
            .map_err(to_py)?;
        Ok(track_result(py, rec, th, thc, big_n))
    }

    /// The mean of (d1, d2, m2) at k.
    #[getter]
    fn theta<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        Ok(vec1(py, &self.lock()?.filter.theta()))
    }
    /// Which of (d1, d2, m2) are states.
    #[getter]
    fn tracked(&self) -> PyResult<(bool, bool, bool)> {
        let t = self.lock()?.filter.tracked();
        Ok((t[0], t[1], t[2]))
    }
    /// The random-walk variance per step of (d1, d2, m2).
    #[getter]
    fn q_theta(&self) -> PyResult<(f64, f64, f64)> {
        let q = self.lock()?.filter.q_theta();
        Ok((q[0], q[1], q[2]))
    }
    /// Its covariance, 3 x 3.
    #[getter]
    fn theta_cov<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        Ok(mat(py, &self.lock()?.filter.theta_cov(), 3, 3))
    }
}

fn track_result(py: Python<'_>, rec: Records, th: Vec<f64>, thc: Vec<f64>, big_n: usize) -> TrackResult {
    let e = rec.into_py(py, None);
    TrackResult {
        x: e.x,
        cov: e.cov,
        zone: e.zone,
        v: e.v,
        updated: e.updated,
        innovation: e.innovation,
        innovation_cov: e.innovation_cov,
        theta: own2(py, th, big_n, 3),
        theta_cov: own3(py, thc, big_n, 3, 3),
    }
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

/// A running particle filter for one-sample-at-a-time or chunked use: the model and
/// the cloud, behind a lock. Its getters have the names of `CoreFilter`'s, plus `ess`
/// and the cloud's.
#[pyclass(frozen, module = "sandlash._core")]
struct CoreParticleFilter {
    state: Mutex<Running<core::ParticleFilter>>,
    what: String,
}

impl HasFilter for CoreParticleFilter {
    type F = core::ParticleFilter;
}

fn particle_method_name(m: core::ParticleMethod) -> &'static str {
    match m {
        core::ParticleMethod::Pf => "pf",
        core::ParticleMethod::Rbpf => "rbpf",
    }
}

streaming_methods! {
CoreParticleFilter, KIND_PARTICLE,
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
        let r = Running { model: model.inner.clone(), spec: model.spec.clone(), filter };
        Ok(CoreParticleFilter::wrap(r, filter_what(particle_method_name(method))))
    }

    /// One step with u(k) and y(k+1); returns whether y(k+1) was used. Runs with the
    /// GIL released (a step over many particles takes a while).
    fn step(&self, py: Python<'_>, u: f64, y: PyReadonlyArray1<'_, f64>) -> PyResult<bool> {
        let y = slice(&y, "y")?;
        let mut g = self.lock()?;
        let r = &mut *g;
        py.detach(|| r.filter.step(&r.model, u, y)).map_err(to_py)
    }

    /// The current time k and the estimate at k as one row (`ess` set), read under one
    /// lock.
    fn current(&self, py: Python<'_>) -> PyResult<(usize, EstimateResult)> {
        let g = self.lock()?;
        let rec = Records::of(&g.filter, g.model.n(), g.model.p());
        Ok((g.filter.k(), rec.into_py(py, Some(vec![g.filter.ess()]))))
    }

    /// One step with u(k) and y(k+1) (the GIL released), then the new k and the
    /// estimate at k as one row, all under one lock.
    fn step_state(&self, py: Python<'_>, u: f64, y: PyReadonlyArray1<'_, f64>) -> PyResult<(usize, EstimateResult)> {
        let y = slice(&y, "y")?;
        let mut g = self.lock()?;
        let r = &mut *g;
        py.detach(|| r.filter.step(&r.model, u, y)).map_err(to_py)?;
        let rec = Records::of(&r.filter, r.model.n(), r.model.p());
        Ok((r.filter.k(), rec.into_py(py, Some(vec![r.filter.ess()]))))
    }

    /// A chunk of N steps (u: N, y: N x p): row i of the result (its `ess` set) is the
    /// estimate after the step with u[i] and y[i]. Runs with the GIL released.
    fn run(&self, py: Python<'_>, u: PyReadonlyArray1<'_, f64>, y: PyReadonlyArray2<'_, f64>) -> PyResult<EstimateResult> {
        let (u, y) = (slice(&u, "u")?, slice(&y, "y")?);
        let mut g = self.lock()?;
        let r = &mut *g;
        let (rec, ess) = py
            .detach(|| {
                let mut rec = Records::new(r.model.n(), r.model.p(), u.len());
                let mut ess = vec![0.0; u.len()];
                r.filter.run_into(&r.model, u, y, rec.out(), &mut ess).map(|_| (rec, ess))
            })
            .map_err(to_py)?;
        Ok(rec.into_py(py, Some(ess)))
    }

    /// The method's name.
    #[getter]
    fn method(&self) -> PyResult<&'static str> {
        Ok(particle_method_name(self.lock()?.filter.method()))
    }
    #[getter]
    fn particles(&self) -> PyResult<usize> {
        Ok(self.lock()?.filter.particles())
    }
    #[getter]
    fn ess(&self) -> PyResult<f64> {
        Ok(self.lock()?.filter.ess())
    }
    #[getter]
    fn resampled(&self) -> PyResult<bool> {
        Ok(self.lock()?.filter.resampled())
    }
    /// The particles' states, (particles, n): [x1; x2] for pf, [x1; m2] for rbpf.
    #[getter]
    fn particle_states<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let g = self.lock()?;
        Ok(mat(py, g.filter.particle_states(), g.filter.particles(), g.model.n()))
    }
    /// The particles' normalised weights, (particles,).
    #[getter]
    fn weights<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        Ok(vec1(py, self.lock()?.filter.weights()))
    }
    /// Indices of the particles the current ones were copied from at the last
    /// resampling (valid when `resampled`).
    #[getter]
    fn ancestors<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<u32>>> {
        Ok(PyArray1::from_slice(py, self.lock()?.filter.ancestors()))
    }
    /// For rbpf the shared covariance P2 of x2 given a particle (n2 x n2, flattened);
    /// empty for pf.
    #[getter]
    fn conditional_cov<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        Ok(vec1(py, self.lock()?.filter.conditional_cov()))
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
    m.add_class::<CoreTracker>()?;
    m.add_class::<SimulationState>()?;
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
    m.add_function(wrap_pyfunction!(ukf_innovations, m)?)?;
    m.add_function(wrap_pyfunction!(ukf_tangent, m)?)?;
    m.add_function(wrap_pyfunction!(clean_output_tangent, m)?)?;
    m.add_function(wrap_pyfunction!(particle_estimate, m)?)?;
    m.add_function(wrap_pyfunction!(track, m)?)?;
    m.add_function(wrap_pyfunction!(restore, m)?)?;
    m.add_function(wrap_pyfunction!(checkpoint_kind, m)?)?;
    m.add_function(wrap_pyfunction!(simulate_from, m)?)?;
    m.add_function(wrap_pyfunction!(simulate_wear_from, m)?)?;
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
