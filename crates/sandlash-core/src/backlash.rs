//! The backlash operator, eqs. (3)-(7) and (16), notes §2.

use crate::real::Real;
use crate::error::Error;

/// The smallest falling slope m2 any estimate of the backlash is run with, relative to
/// m1 (m2 >= `M2_FLOOR * m1`): the model floor shared by the tracker's sigma points
/// ([`crate::track`]), the identification's fits (`sandlash.identify`) and, through
/// `sandlash._core.M2_FLOOR`, the Python layer. A backlash needs m2 > 0; the floor keeps
/// an estimate that drifts there finite (the falling line's threshold is v / m2).
pub const M2_FLOOR: Real = 1e-3;

/// The zone the backlash is in at a time step (notes §2, table).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Zone {
    /// Zone 1: the input pushes the rising line, v = m1 (o - d1).
    Rising = 1,
    /// Zone 2: inside the dead band, the output holds, v = v(k-1).
    Memory = 2,
    /// Zone 3: the input pushes the falling line, v = m2 (o + d2).
    Falling = 3,
}

/// Backlash parameters: slopes `m1`, `m2` > 0, half-widths `d1`, `d2` >= 0 (the paper's
/// D1, D2) and the initial memory `v0` = v(-1).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Backlash {
    /// Slope of the rising line.
    pub m1: Real,
    /// Slope of the falling line.
    pub m2: Real,
    /// Half-width of the dead band on the rising side.
    pub d1: Real,
    /// Half-width of the dead band on the falling side.
    pub d2: Real,
    /// Output before the first sample, v(-1).
    pub v0: Real,
}

impl Backlash {
    /// Checked constructor.
    pub fn new(m1: Real, m2: Real, d1: Real, d2: Real, v0: Real) -> Result<Self, Error> {
        let checks: [(&'static str, Real, bool); 5] = [
            ("m1", m1, m1 > 0.0),
            ("m2", m2, m2 > 0.0),
            ("d1", d1, d1 >= 0.0),
            ("d2", d2, d2 >= 0.0),
            ("v0", v0, true),
        ];
        for (field, value, ok) in checks {
            if !value.is_finite() {
                return Err(Error::NonFinite { field, index: 0 });
            }
            if !ok {
                let reason = if field.starts_with('m') { "must be > 0" } else { "must be >= 0" };
                return Err(Error::Invalid { field, reason });
            }
        }
        Ok(Backlash { m1, m2, d1, d2, v0 })
    }

    /// One step of the backlash: from the input `o` = o(k), the previous input
    /// `o_prev` = o(k-1) and the previous output `v_prev` = v(k-1), the output v(k) and
    /// the zone. Ties follow the table literally: the thresholds are strict and delta = 0
    /// may engage either side, rising tested first (notes §2), so an o(0) outside the
    /// dead band engages at once on either side, as the play operator does.
    #[inline]
    pub fn step(&self, o: Real, o_prev: Real, v_prev: Real) -> (Real, Zone) {
        // delta(k) = o(k) - o(k-1), eq. (4)
        let delta = o - o_prev;
        if delta >= 0.0 && o > v_prev / self.m1 + self.d1 {
            // f1k = 1: v = m1 (o - D1), eq. (5)
            (self.m1 * (o - self.d1), Zone::Rising)
        } else if delta <= 0.0 && o < v_prev / self.m2 - self.d2 {
            // f2k = 1: v = m2 (o + D2), eq. (5)
            (self.m2 * (o + self.d2), Zone::Falling)
        } else {
            // f3k = 0: v = v(k-1), eq. (6)
            (v_prev, Zone::Memory)
        }
    }

    /// The play operator: v(k) = max(m1 (o - d1), min(m2 (o + d2), v(k-1))), the
    /// output pushed onto the band [m1 (o - d1), m2 (o + d2)] from v(k-1), rising tested
    /// first. For a memory that lies within the band at o(k-1) (every memory the
    /// backlash itself produces) it is [`Backlash::step`]'s output, without the
    /// direction of motion; unlike `step` it is continuous in (o, v_prev) everywhere,
    /// which the unscented filter's sigma points need: they combine o(k), o(k-1) and
    /// v(k-1) freely, and `step` jumps where delta changes sign at a memory outside
    /// the band.
    #[inline]
    pub fn play(&self, o: Real, v_prev: Real) -> Real {
        let rising = self.m1 * (o - self.d1);
        let falling = self.m2 * (o + self.d2);
        if rising > v_prev {
            rising
        } else if falling < v_prev {
            falling.max(rising)
        } else {
            v_prev
        }
    }

    /// The backlash on a whole sequence, with v(-1) = v0 and o(-1) = o(0).
    /// Writes v(k) into `v` and the zone code (1, 2, 3) into `zone`.
    pub fn apply_into(&self, o: &[Real], v: &mut [Real], zone: &mut [u8]) -> Result<(), Error> {
        let n = o.len();
        if v.len() != n {
            return Err(Error::Dimension { field: "v", expected: n, got: v.len() });
        }
        if zone.len() != n {
            return Err(Error::Dimension { field: "zone", expected: n, got: zone.len() });
        }
        if let Some(index) = o.iter().position(|x| !x.is_finite()) {
            return Err(Error::NonFinite { field: "o", index });
        }
        let (mut o_prev, mut v_prev) = (o.first().copied().unwrap_or(0.0), self.v0);
        for k in 0..n {
            let (vk, zk) = self.step(o[k], o_prev, v_prev);
            v[k] = vk;
            zone[k] = zk as u8;
            o_prev = o[k];
            v_prev = vk;
        }
        Ok(())
    }
}

#[cfg(all(test, not(feature = "f32")))]
mod tests {
    use super::*;

    fn run(b: &Backlash, o: &[f64]) -> ([f64; 16], [u8; 16]) {
        let mut v = [0.0; 16];
        let mut z = [0u8; 16];
        b.apply_into(o, &mut v[..o.len()], &mut z[..o.len()]).unwrap();
        (v, z)
    }

    #[test]
    fn each_zone_and_memory() {
        let b = Backlash::new(1.0, 1.0, 0.5, 0.5, 0.0).unwrap();
        // up into the rising line, back into the band, down onto the falling line
        let o = [0.0, 1.0, 2.0, 1.5, 1.2, -1.0];
        let (v, z) = run(&b, &o);
        assert_eq!(&z[..6], &[2, 1, 1, 2, 2, 3]);
        assert_eq!(&v[..6], &[0.0, 0.5, 1.5, 1.5, 1.5, -0.5]);
    }

    #[test]
    fn ties_are_literal() {
        let b = Backlash::new(1.0, 1.0, 0.5, 0.5, 0.0).unwrap();
        // o exactly at the threshold is not rising (strict >); delta = 0 above it is.
        let o = [0.5, 0.7, 0.7];
        let (v, z) = run(&b, &o);
        assert_eq!(&z[..3], &[2, 1, 2]);
        // second 0.7: threshold is now v/m1 + d1 = 0.2 + 0.5 = 0.7, strict: memory
        assert_eq!(v[1], 0.7 - 0.5);
        assert_eq!(v[2], v[1]);
        // first sample with o(0) far above: delta(0) = 0 engages the rising side
        let (v, z) = run(&b, &[3.0]);
        assert_eq!((v[0], z[0]), (2.5, 1));
        // first sample far below: delta(0) = 0 engages the falling side too (notes §2,
        // changed 2026-12-16), v = m2 (o + d2)
        let (v, z) = run(&b, &[-3.0]);
        assert_eq!((v[0], z[0]), (-2.5, 3));
        // a constant o below the band: falls at k = 0, then holds on the falling line
        let (v, z) = run(&b, &[-3.0, -3.0, -3.0]);
        assert_eq!(&z[..3], &[3, 2, 2]);
        assert_eq!(&v[..3], &[-2.5, -2.5, -2.5]);
    }

    #[test]
    fn v0_and_unequal_slopes() {
        let b = Backlash::new(0.8, 1.25, 0.01, 0.03, 1.0).unwrap();
        // band around v0 = 1: rising above 1/0.8 + 0.01 = 1.26; after v = 0.8 (1.3 - 0.01)
        // = 1.032 falling below 1.032/1.25 - 0.03 = 0.7956
        let (v, z) = run(&b, &[1.0, 1.2, 1.3, 0.80, 0.7]);
        assert_eq!(&z[..5], &[2, 2, 1, 2, 3]);
        assert_eq!(v[0], 1.0);
        assert!((v[2] - 0.8 * (1.3 - 0.01)).abs() < 1e-15);
        assert!((v[4] - 1.25 * (0.7 + 0.03)).abs() < 1e-15);
    }

    #[test]
    fn play_is_the_band_clamp_and_continuous() {
        let b = Backlash::new(1.0, 0.9, 0.5, 0.4, 0.0).unwrap();
        // above the band: the rising line; below: the falling line; inside: held
        assert_eq!(b.play(2.0, 0.0), 1.5);
        assert!((b.play(-2.0, 0.0) - 0.9 * (-2.0 + 0.4)).abs() < 1e-15);
        assert_eq!(b.play(0.1, 0.2), 0.2);
        // a memory outside the band at o (which a sigma point may combine): `step`
        // holds it when o is falling and jumps to the rising line when o is rising,
        // the play operator takes the line in both cases
        let (o, v_prev) = (2.0, 0.0);
        assert_eq!(b.step(o, o + 1e-12, v_prev).0, 0.0);
        assert_eq!(b.step(o, o - 1e-12, v_prev).0, 1.5);
        assert_eq!(b.play(o, v_prev), 1.5);
        // where the lines cross (far out, unequal slopes) the rising line wins
        let c = Backlash::new(1.0, 0.5, 0.1, 0.1, 0.0).unwrap();
        assert_eq!(c.play(10.0, 20.0), 9.9);
    }

    #[test]
    fn rejects_bad_parameters() {
        assert!(matches!(Backlash::new(0.0, 1.0, 0.0, 0.0, 0.0), Err(Error::Invalid { field: "m1", .. })));
        assert!(matches!(Backlash::new(1.0, 1.0, -0.1, 0.0, 0.0), Err(Error::Invalid { field: "d1", .. })));
        assert!(matches!(Backlash::new(1.0, f64::NAN, 0.0, 0.0, 0.0), Err(Error::NonFinite { field: "m2", .. })));
        let b = Backlash::new(1.0, 1.0, 0.0, 0.0, 0.0).unwrap();
        let mut v = [0.0; 2];
        let mut z = [0u8; 2];
        assert!(matches!(b.apply_into(&[0.0, f64::NAN], &mut v, &mut z), Err(Error::NonFinite { field: "o", index: 1 })));
    }
}
