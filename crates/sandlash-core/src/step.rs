//! What the filters' steps share: the checks on a prior and on a step's arguments, the
//! one trait through which a running filter's state is read ([`FilterState`]), and the
//! caller-owned row buffers of the batch runs ([`EstimateOut`]).

use crate::real::Real;
use crate::error::Error;
use crate::linalg::relative_asymmetry;
use crate::real::ASYMMETRY_TOL;
use crate::model::Model;

/// The state of a running filter at time k, read the same way for every filter
/// ([`crate::Filter`], [`crate::UnscentedFilter`],
// (a link only where the particle filters are built, with `std`)
#[cfg_attr(feature = "std", doc = " [`crate::ParticleFilter`],")]
#[cfg_attr(not(feature = "std"), doc = " `ParticleFilter` (with `std`),")]
/// [`crate::Tracker`] and the [`crate::Estimator`] that holds one of the first two).
pub trait FilterState {
    /// The time index k of the current estimate.
    fn k(&self) -> usize;
    /// x̂(k), n entries.
    fn x(&self) -> &[Real];
    /// P(k), n x n row-major, copied into `out` (n * n entries).
    fn cov_into(&self, out: &mut [Real]);
    /// ô(k): the estimated backlash input C1 x̂1(k).
    fn o(&self) -> Real;
    /// v̂(k): the estimated backlash output.
    fn v(&self) -> Real;
    /// zone(k): 1 (rising), 2 (memory), 3 (falling), or 0 for a model without backlash
    /// (the conventional KF).
    fn zone(&self) -> u8;
    /// Whether the last step used a measurement.
    fn updated(&self) -> bool;
    /// The last step's innovation y - C x̂(k|k-1), p entries, NaN where not used.
    fn innovation(&self) -> &[Real];
    /// Its covariance S, p x p, NaN where not used.
    fn innovation_cov(&self) -> &[Real];
}

/// Implements [`FilterState`] for `$ty` by reading it from `$inner` (an expression in
/// `$s`, the filter): one line per accessor, written once for every wrapper.
macro_rules! delegate_filter_state {
    ($ty:ty, |$s:ident| $inner:expr) => {
        impl $crate::step::FilterState for $ty {
            #[inline]
            fn k(&self) -> usize {
                let $s = self;
                $inner.k()
            }
            #[inline]
            fn x(&self) -> &[$crate::Real] {
                let $s = self;
                $inner.x()
            }
            #[inline]
            fn cov_into(&self, out: &mut [$crate::Real]) {
                let $s = self;
                $inner.cov_into(out)
            }
            #[inline]
            fn o(&self) -> $crate::Real {
                let $s = self;
                $inner.o()
            }
            #[inline]
            fn v(&self) -> $crate::Real {
                let $s = self;
                $inner.v()
            }
            #[inline]
            fn zone(&self) -> u8 {
                let $s = self;
                $inner.zone()
            }
            #[inline]
            fn updated(&self) -> bool {
                let $s = self;
                $inner.updated()
            }
            #[inline]
            fn innovation(&self) -> &[$crate::Real] {
                let $s = self;
                $inner.innovation()
            }
            #[inline]
            fn innovation_cov(&self) -> &[$crate::Real] {
                let $s = self;
                $inner.innovation_cov()
            }
        }
    };
}
pub(crate) use delegate_filter_state;

/// The checks on a Gaussian prior x̂(0) = `x0`, P(0) = `p0` (n x n) for the model `m`:
/// dimensions, finiteness, P0 symmetric with a non-negative diagonal.
pub(crate) fn check_prior(m: &Model, x0: &[Real], p0: &[Real]) -> Result<(), Error> {
    let n = m.n();
    if x0.len() != n {
        return Err(Error::Dimension { field: "x0", expected: n, got: x0.len() });
    }
    if p0.len() != n * n {
        return Err(Error::Dimension { field: "P0", expected: n * n, got: p0.len() });
    }
    if let Some(index) = x0.iter().position(|v| !v.is_finite()) {
        return Err(Error::NonFinite { field: "x0", index });
    }
    if let Some(index) = p0.iter().position(|v| !v.is_finite()) {
        return Err(Error::NonFinite { field: "P0", index });
    }
    if relative_asymmetry(p0, n) > ASYMMETRY_TOL {
        return Err(Error::Invalid { field: "P0", reason: "must be symmetric" });
    }
    if (0..n).any(|i| p0[i * n + i] < 0.0) {
        return Err(Error::Invalid { field: "P0", reason: "must have a non-negative diagonal" });
    }
    Ok(())
}

/// The checks every filter's step makes on its arguments before touching its state:
/// the model has the filter's dimensions (n1, n2, p), `y` has p entries that are finite
/// or NaN (missing), and `u` is finite (`k` is reported as its index).
pub(crate) fn check_step(m: &Model, n1: usize, n2: usize, p: usize, k: usize, u: Real, y: &[Real]) -> Result<(), Error> {
    if m.n1() != n1 || m.n2() != n2 || m.p() != p {
        return Err(Error::Invalid { field: "model", reason: "has other dimensions than the filter" });
    }
    if y.len() != p {
        return Err(Error::Dimension { field: "y", expected: p, got: y.len() });
    }
    if !u.is_finite() {
        return Err(Error::NonFinite { field: "u", index: k });
    }
    if let Some(index) = y.iter().position(|v| v.is_infinite()) {
        return Err(Error::NonFinite { field: "y", index });
    }
    Ok(())
}

/// A step error from a batch run, with the flat index into the caller's whole `u` or `y`
/// (the step itself only knows the entry within y(k)): the step from k - 1 to k.
pub(crate) fn at_step(e: Error, k: usize, p: usize) -> Error {
    match e {
        Error::NonFinite { field: "u", .. } => Error::NonFinite { field: "u", index: k - 1 },
        Error::NonFinite { field: "y", index } => Error::NonFinite { field: "y", index: k * p + index },
        other => other,
    }
}

/// A step error from a chunk run ([`run_chunk`]), with the flat index into the
/// chunk's `u` or `y`: row i is the step taken with u[i] and y[i].
pub(crate) fn at_row(e: Error, i: usize, p: usize) -> Error {
    match e {
        Error::NonFinite { field: "u", .. } => Error::NonFinite { field: "u", index: i },
        Error::NonFinite { field: "y", index } => Error::NonFinite { field: "y", index: i * p + index },
        other => other,
    }
}

/// The chunk loop of a running filter (the streaming counterpart of [`run_rows`]):
/// row i is the state after one step with u[i] and y[i] (`y` is N x p), written from
/// the filter's [`FilterState`]; `extra` writes whatever else a caller records per row.
/// The rows of consecutive chunks are, bit for bit, rows 1.. of one batch run over the
/// whole record, since both call the same step in the same order. On a step error
/// (reported at its flat index in the chunk, [`at_row`]) the filter holds the state
/// after the rows before it, and those rows are written.
#[inline(always)]
pub(crate) fn run_chunk<F: FilterState>(f: &mut F, u: &[Real], y: &[Real], p: usize, out: &mut EstimateOut<'_>,
                                        mut step: impl FnMut(&mut F, Real, &[Real]) -> Result<bool, Error>,
                                        mut extra: impl FnMut(usize, &F)) -> Result<(), Error> {
    for i in 0..u.len() {
        step(f, u[i], &y[i * p..(i + 1) * p]).map_err(|e| at_row(e, i, p))?;
        out.write(i, f);
        extra(i, f);
    }
    Ok(())
}

/// Caller-owned output buffers of the batch and chunk runs ([`crate::estimate_into`],
/// [`crate::Estimator::run_into`],
// (a link only where the particle filters are built, with `std`)
#[cfg_attr(feature = "std", doc = " [`crate::particle_estimate_into`],")]
#[cfg_attr(not(feature = "std"), doc = " `particle_estimate_into` (with `std`),")]
/// [`crate::track_into`]), N rows each.
pub struct EstimateOut<'a> {
    /// x̂(k), N x n.
    pub x: &'a mut [Real],
    /// P(k), N x n x n.
    pub p: &'a mut [Real],
    /// zone(k), N.
    pub zone: &'a mut [u8],
    /// v̂(k), N.
    pub v: &'a mut [Real],
    /// 1 where the update was applied at k, N.
    pub updated: &'a mut [u8],
    /// The innovation at k, N x p (NaN where not applied).
    pub innovation: &'a mut [Real],
    /// Its covariance S at k, N x p x p (NaN where not applied).
    pub innovation_cov: &'a mut [Real],
}

impl EstimateOut<'_> {
    /// Checks every buffer (and `y`, `y_len` entries) against N steps, n states, p outputs.
    pub(crate) fn check(&self, y_len: usize, big_n: usize, n: usize, p: usize) -> Result<(), Error> {
        let checks = [
            ("y", y_len, big_n * p),
            ("out.x", self.x.len(), big_n * n),
            ("out.p", self.p.len(), big_n * n * n),
            ("out.zone", self.zone.len(), big_n),
            ("out.v", self.v.len(), big_n),
            ("out.updated", self.updated.len(), big_n),
            ("out.innovation", self.innovation.len(), big_n * p),
            ("out.innovation_cov", self.innovation_cov.len(), big_n * p * p),
        ];
        for (field, got, expected) in checks {
            if got != expected {
                return Err(Error::Dimension { field, expected, got });
            }
        }
        Ok(())
    }

    /// Row k of P(k) (n x n), for the caller to fill.
    #[inline(always)]
    pub(crate) fn cov_row(&mut self, k: usize, n: usize) -> &mut [Real] {
        &mut self.p[k * n * n..(k + 1) * n * n]
    }

    /// Writes row k of everything but P.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn write_row(&mut self, k: usize, x: &[Real], zone: u8, v: Real, updated: bool, innovation: &[Real],
                            innovation_cov: &[Real]) {
        let (n, p, pp) = (x.len(), innovation.len(), innovation_cov.len());
        self.x[k * n..(k + 1) * n].copy_from_slice(x);
        self.zone[k] = zone;
        self.v[k] = v;
        self.updated[k] = updated as u8;
        self.innovation[k * p..(k + 1) * p].copy_from_slice(innovation);
        self.innovation_cov[k * pp..(k + 1) * pp].copy_from_slice(innovation_cov);
    }

    /// Writes row k, P included, from a running filter.
    #[inline(always)]
    pub(crate) fn write(&mut self, k: usize, f: &impl FilterState) {
        let n = f.x().len();
        f.cov_into(self.cov_row(k, n));
        self.write_row(k, f.x(), f.zone(), f.v(), f.updated(), f.innovation(), f.innovation_cov());
    }
}

/// The batch loop shared by the filters without a specialised one: row 0 is the state
/// at k = 0, row k follows from `step` with u(k-1) and y(k) (`y` is N x p), and every
/// row is written from the filter's [`FilterState`]; `extra` writes whatever else a
/// caller records per row. A step error is reported at its flat index ([`at_step`]).
#[inline(always)]
pub(crate) fn run_rows<F: FilterState>(f: &mut F, u: &[Real], y: &[Real], p: usize, out: &mut EstimateOut<'_>,
                                       mut step: impl FnMut(&mut F, Real, &[Real]) -> Result<bool, Error>,
                                       mut extra: impl FnMut(usize, &F)) -> Result<(), Error> {
    for k in 0..u.len() {
        if k > 0 {
            step(f, u[k - 1], &y[k * p..(k + 1) * p]).map_err(|e| at_step(e, k, p))?;
        }
        out.write(k, f);
        extra(k, f);
    }
    Ok(())
}
